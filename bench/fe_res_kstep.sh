#!/bin/sh
# FE + Res vs FE on the k-step error of the held-out scenes (docs/multistep.md, "FE + Res").
# The protocol of docs/multistep.md's Results: quick-preset sizes, 100 training steps,
# trained on scene0/2/3/4/6/7 collected with `collect --scene all --minutes 4 --seed 0`,
# `terrafe kstep` defaults (100 windows per model, 10 s, 100 examples) on scene5 and scene1,
# both coefficient protocols (the 100 preceding transitions; random examples elsewhere).
#
#   bench/fe_res_kstep.sh [OUT]        (env: TERRAFE=<binary>, SEEDS="0 1 2", STEPS=100, THREADS=2)
#
# Then `terrafe compare` streams fe-rls, fe-res-rls and fe-window over the same models.
# Reruns skip what is already there (collect, each training); kstep and compare always rerun.
set -eu
BIN=${TERRAFE:-build/apps/terrafe/terrafe}
OUT=${1:-/tmp/terrafe_fe_res_kstep}
SEEDS=${SEEDS:-"0 1 2"}
STEPS=${STEPS:-100}
THREADS=${THREADS:-2}
mkdir -p "$OUT"
uptime >"$OUT/load.txt"
[ -d "$OUT/data" ] || "$BIN" collect --scene all --minutes 4 --seed 0 --out "$OUT/data" -q
models=""
for seed in $SEEDS; do
  for kind in fe fe-res; do
    dir="$OUT/models/$kind-$seed"
    if [ ! -f "$dir/checkpoint/model.json" ]; then
      /usr/bin/time -f "$kind seed $seed: %e s" -a -o "$OUT/train_times.txt" \
        "$BIN" train --model "$kind" --data "$OUT/data" --preset quick --steps "$STEPS" --seed "$seed" \
        --threads "$THREADS" --out "$dir" -q
    fi
    models="$models --model $dir --label $kind"
  done
done
for from in preceding elsewhere; do
  # shellcheck disable=SC2086 # $models is a list of options
  "$BIN" kstep $models --data "$OUT/data" --examples-from "$from" --out "$OUT/kstep_$from" -q
done
# Streaming: RLS on dx − g_res (fe-res-rls) beside fe-rls and fe-window, the same models.
fe=""; feres=""
for seed in $SEEDS; do fe="$fe $OUT/models/fe-$seed"; feres="$feres $OUT/models/fe-res-$seed"; done
D="$OUT/data"
# shellcheck disable=SC2086
"$BIN" compare --fe $fe --fe-res $feres --methods fe-rls,fe-res-rls,fe-window --data "$D/scene5" "$D/scene1" \
  --prior-data "$D/scene0" "$D/scene2" "$D/scene3" "$D/scene4" "$D/scene6" "$D/scene7" --out "$OUT/compare" -q
uptime >>"$OUT/load.txt"
echo "tables: $OUT/kstep_preceding/kstep.md $OUT/kstep_elsewhere/kstep.md $OUT/compare/ (compare.md)"

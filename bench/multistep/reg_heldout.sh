#!/usr/bin/env bash
# Issue 13 item 5: the tuned prior-shrunk fits on the HELD-OUT cells (scene5, scene1, wide_slip;
# Jackal ice5; --examples-from preceding|elsewhere), FE-1step and FE-10step, 3 seeds, the same
# windows as issue13_table.sh's kstep runs (--rollouts 100 --seed 0), so its ls / rollout / NODE
# rows stand beside these. One kstep process at a time, nice -n 10.
#
# Usage: bench/multistep/reg_heldout.sh OUT ISSUE13_ROOT JACKAL_LOGS MAP_WEIGHTS RIDGE_WEIGHTS
#   ISSUE13_ROOT: issue13_table.sh's OUT (models/, data/); MAP_WEIGHTS e.g. "10,inf"; RIDGE_WEIGHTS e.g. "0.01"
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"; root="$(cd "$here/../.." && pwd)"
[[ $# -ge 5 ]] || { sed -n '2,9p' "$0"; exit 2; }
OUT="$1"; SRC="$2"; JACKAL="$3"; MAP_W="$4"; RIDGE_W="$5"
TERRAFE="${TERRAFE:-$root/build/apps/terrafe/terrafe}"
source "$here/jobs.sh"
LABELS="${LABELS:-FE-1step FE-10step}"; SETS="${SETS:-sim jackal}"
mkdir -p "$OUT"
{
  echo "date: $(date -u +%FT%TZ)"; echo "terrafe: $TERRAFE"; echo "git: $(git -C "$root" rev-parse HEAD 2>/dev/null || echo unknown)"
  echo "models: $SRC/models/<set>/<LABEL>-seed{0,1,2}, labels $LABELS, sets $SETS"
  echo "kstep: --rollouts 100 --seed 0 (defaults otherwise); prior: the models' training scenes (data.json), FitBayesPrior shrink 0.1"
  echo "map weights: $MAP_W; prior-ridge weights: $RIDGE_W"
  echo "load at start: $(uptime)"
} >> "$OUT/run_config.txt"
for set in $SETS; do
  case "$set" in
    sim) data=("$SRC/data/sim" "$SRC/data/offline"); scenes=scene5,scene1,wide_slip ;;
    jackal) data=("$JACKAL"); scenes=ice5 ;;
  esac
  for protocol in preceding elsewhere; do
    for label in $LABELS; do
      m=(); l=()
      for seed in 0 1 2; do m+=("$SRC/models/$set/$label-seed$seed"); l+=("$label"); done
      for spec in "map:$MAP_W" "prior-ridge:$RIDGE_W"; do
        IFS=: read -r est weights <<<"$spec"
        kstep_once "$set $protocol $label $est" "$OUT/$set-$protocol/$label-$est" --model "${m[@]}" \
          --label "${l[@]}" --data "${data[@]}" --scenes "$scenes" --examples-from "$protocol" --rollouts 100 \
          --seed 0 --estimators "$est" --prior-weights "$weights"
      done
    done
  done
done
echo "done $(date -u +%T)"

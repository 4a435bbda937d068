#!/usr/bin/env bash
# Issue 13 item 5: tune the weight of the prior-shrunk coefficient fits (kstep estimators map and
# prior-ridge) on the TRAINING scenes, leave-one-scene-out: kstep scores each training scene with the
# prior fitted on the other training scenes (it always leaves the evaluated scene out), so no held-out
# scene is looked at. One kstep process at a time, --threads n/a (kstep is single-threaded), nice -n 10.
#
# Usage: bench/multistep/reg_tune.sh OUT MODELS_ROOT DATA_ROOT [set] [protocol] [rollouts]
#   MODELS_ROOT: <root>/models/{sim,jackal}/<LABEL>-seed{0,1,2} (issue13_table.sh's layout)
#   DATA_ROOT:   <root>/data/sim (simulator) ; the Jackal logs with set=jackal (DATA_ROOT = the log folder)
#   set: sim (default; training scenes scene0/2/3/4/6/7) or jackal (grass, gravel, mulch)
#   protocol: preceding (default) or elsewhere; rollouts per model and scene (default 50)
# Writes OUT/<set>-<protocol>/<LABEL>-{map,prior-ridge}/ (kstep outputs) and OUT/run_config.txt.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"; root="$(cd "$here/../.." && pwd)"
[[ $# -ge 3 ]] || { sed -n '2,14p' "$0"; exit 2; }
OUT="$1"; MODELS="$2"; DATA="$3"; SET="${4:-sim}"; PROTOCOL="${5:-preceding}"; ROLLOUTS="${6:-50}"
TERRAFE="${TERRAFE:-$root/build/apps/terrafe/terrafe}"
source "$here/jobs.sh"
MAP_WEIGHTS="${MAP_WEIGHTS:-1,10,100,inf}"
RIDGE_WEIGHTS="${RIDGE_WEIGHTS:-0.001,0.01,0.1}"
LABELS="${LABELS:-FE-1step FE-10step}"
case "$SET" in
  sim) SCENES=scene0,scene2,scene3,scene4,scene6,scene7; data=("$DATA") ;;
  jackal) SCENES=grass,gravel,mulch; data=("$DATA") ;;
  *) echo "unknown set '$SET'" >&2; exit 2 ;;
esac
mkdir -p "$OUT"
{
  echo "date: $(date -u +%FT%TZ)"; echo "terrafe: $TERRAFE"; echo "git: $(git -C "$root" rev-parse HEAD 2>/dev/null || echo unknown)"
  echo "set: $SET, scenes (leave-one-out: the prior of each from the others): $SCENES"
  echo "protocol: --examples-from $PROTOCOL, --rollouts $ROLLOUTS --seed 0 (kstep defaults otherwise)"
  echo "models: $MODELS/$SET/<LABEL>-seed{0,1,2}, labels $LABELS"
  echo "map weights: $MAP_WEIGHTS; prior-ridge weights: $RIDGE_WEIGHTS"
  echo "load at start: $(uptime)"
} >> "$OUT/run_config.txt"
for label in $LABELS; do
  m=(); l=()
  for seed in 0 1 2; do m+=("$MODELS/$SET/$label-seed$seed"); l+=("$label"); done
  for spec in "ls,map:$MAP_WEIGHTS:map" "prior-ridge:$RIDGE_WEIGHTS:prior-ridge"; do
    IFS=: read -r est weights name <<<"$spec"
    kstep_once "$label $name" "$OUT/$SET-$PROTOCOL/$label-$name" --model "${m[@]}" --label "${l[@]}" \
      --data "${data[@]}" --scenes "$SCENES" --examples-from "$PROTOCOL" --rollouts "$ROLLOUTS" --seed 0 \
      --estimators "$est" --prior-weights "$weights"
  done
done
echo "done $(date -u +%T)"

#!/usr/bin/env bash
# Issue 13's evaluation table, end to end and resumable:
#   collect (the 8 simulator scenes + the off-line terrain configs/terrains/wide_slip.json),
#   train (FE and NODE, one-step and 10-step loss, N seeds, on the simulator's training scenes
#   and on the Jackal grass/gravel/mulch logs), eval (one-step MSE), kstep (scene5, scene1,
#   wide_slip; Jackal ice5; both coefficient protocols; both FE estimators), and one markdown
#   table (table.md) of position/heading error at 1/5/10 s, accumulated MSE at 10 s, the one-step
#   table beside it and the training time of each loss.
#
# Usage: bench/multistep/issue13_table.sh OUT [options]
#   --terrafe BIN        terrafe binary (default: build/apps/terrafe/terrafe of this checkout)
#   --jackal DIR         the Jackal logs (default: ../shared/data/jackal-bluebonnet of this checkout)
#   --sets "sim jackal"  which data sets to run (default both)
#   --seeds "0 1 2"      training seeds (default 0 1 2)
#   --steps N            training steps (default 100; quick-preset sizes)
#   --minutes M          simulated minutes per scene (default 4)
#   --horizon H          the multi-step loss's horizon (default 10, schedule over 30 steps)
#   --random-split       multi-step models on the default random 80/20 split instead of
#                        --contiguous-split (the default here: windows stay whole)
#   --extra-model 'LABEL:KIND[:TRAIN FLAGS]'
#                        one more model, trained with the same protocol (`terrafe train --model
#                        KIND TRAIN FLAGS`, all seeds, both sets) and scored like the others; KIND
#                        other than node is treated as an FE (scored with both estimators).
#                        Repeatable; e.g. --extra-model 'FE+Res:fe:--residual' once branch res
#                        has landed (whatever its flag is).
#   --jobs N             processes at once (default 2); each runs with --threads 1 under nice -n 10
#   --windows N          kstep rollouts per model and scene (default 100)
#   --table-only         only rebuild table.md from what is finished
#   --slots DIR          share DIR's lock files (DIR/slot*) with other scripts (issue13_navigate.sh):
#                        a job runs only while it holds one (flock), so all of them together run
#                        at most as many processes as DIR has slot files
# Every job writes OUT/jobs/<name>.log and, when it succeeded, OUT/jobs/<name>.done; a rerun skips
# finished jobs (training also resumes from its checkpoint). OUT/run_config.txt records the
# effective options and seeds. Needs bash, xargs and python3 (standard library only).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
[[ $# -ge 1 ]] || { sed -n '2,30p' "$0"; exit 2; }
OUT="$1"; shift
TERRAFE="$root/build/apps/terrafe/terrafe"
JACKAL="$root/../shared/data/jackal-bluebonnet"
SETS="sim jackal"; SEEDS="0 1 2"; STEPS=100; MINUTES=4; HORIZON=10; SPLIT="--contiguous-split"
JOBS=2; WINDOWS=100; TABLE_ONLY=0; SLOTS=""
EXTRA=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --terrafe) TERRAFE="$2"; shift 2 ;;
    --jackal) JACKAL="$2"; shift 2 ;;
    --sets) SETS="$2"; shift 2 ;;
    --seeds) SEEDS="$2"; shift 2 ;;
    --steps) STEPS="$2"; shift 2 ;;
    --minutes) MINUTES="$2"; shift 2 ;;
    --horizon) HORIZON="$2"; shift 2 ;;
    --random-split) SPLIT=""; shift ;;
    --extra-model) EXTRA+=("$2"); shift 2 ;;
    --jobs) JOBS="$2"; shift 2 ;;
    --windows) WINDOWS="$2"; shift 2 ;;
    --table-only) TABLE_ONLY=1; shift ;;
    --slots) SLOTS="$2"; shift 2 ;;
    *) echo "unknown option '$1'" >&2; exit 2 ;;
  esac
done
if [[ -n "$SLOTS" ]]; then SLOTS="$(cd "$SLOTS" && pwd)"; fi
[[ -x "$TERRAFE" ]] || { echo "no terrafe binary at $TERRAFE (build it, or --terrafe)" >&2; exit 1; }
mkdir -p "$OUT/jobs"
OUT="$(cd "$OUT" && pwd)"
TERRAIN="$root/configs/terrains/wide_slip.json"
SIM="$OUT/data/sim"; OFF="$OUT/data/offline"

# Models: label, kind, train flags. The built-in four, then the extras.
LABELS=(FE-1step FE-${HORIZON}step NODE-1step NODE-${HORIZON}step)
KINDS=(fe fe node node)
MULTI="--horizon-steps $HORIZON --horizon-schedule-steps 30 $SPLIT"
FLAGS=("" "$MULTI" "" "$MULTI")
for spec in "${EXTRA[@]}"; do
  IFS=: read -r label kind flags <<<"$spec"
  [[ -n "$label" && -n "$kind" ]] || { echo "bad --extra-model '$spec' (LABEL:KIND[:FLAGS])" >&2; exit 2; }
  LABELS+=("$label"); KINDS+=("$kind"); FLAGS+=("${flags:-}")
done

if [[ $TABLE_ONLY -eq 0 ]]; then   # the running instance's record stays as it is
  {
    echo "date: $(date -u +%FT%TZ)"; echo "terrafe: $TERRAFE"; echo "git: $(git -C "$root" rev-parse HEAD 2>/dev/null || echo unknown)"
    echo "sets: $SETS"; echo "seeds: $SEEDS"; echo "collect seed: 0, minutes per scene: $MINUTES"
    echo "train: --preset quick --steps $STEPS --threads 1"; echo "kstep: --rollouts $WINDOWS --seed 0 (defaults otherwise)"
    echo "eval: --seed 0 (defaults otherwise)"; echo "jackal: $JACKAL"; echo "off-line terrain: $TERRAIN"
    for i in "${!LABELS[@]}"; do echo "model ${LABELS[$i]}: --model ${KINDS[$i]} ${FLAGS[$i]}"; done
  } > "$OUT/run_config.txt"
fi

source "$here/jobs.sh"
export -f run_job acquire_slot
export OUT SLOTS

# Runs the jobs of a file (one per line: name, then the command, shell-quoted) JOBS at a time.
run_stage() {
  local file="$1"
  [[ -s "$file" ]] || return 0
  local status=0
  xargs -P "$JOBS" -d '\n' -n 1 bash -c 'eval "run_job $1"' _ < "$file" || status=$?
  return $status
}
q() { printf '%q ' "$@"; }

set_data()   { case "$1" in sim) echo "$SIM $OFF" ;; jackal) echo "$JACKAL" ;; esac; }
set_scenes() { case "$1" in sim) echo "scene5 scene1 wide_slip" ;; jackal) echo "ice5" ;; esac; }
model_dir()  { echo "$OUT/models/$1/$2-seed$3"; }

if [[ $TABLE_ONLY -eq 0 ]]; then
  # 1. Collect.
  : > "$OUT/jobs/stage1"
  if [[ " $SETS " == *" sim "* ]]; then
    echo "collect-sim $(q "$TERRAFE" collect --scene all --minutes "$MINUTES" --seed 0 --out "$SIM" --quiet)" >> "$OUT/jobs/stage1"
    echo "collect-offline $(q "$TERRAFE" collect --terrain "$TERRAIN" --scene wide_slip --minutes "$MINUTES" --seed 0 --out "$OFF/wide_slip" --quiet)" >> "$OUT/jobs/stage1"
  fi
  run_stage "$OUT/jobs/stage1"

  # Then per set (the simulator's results come out before the Jackal's are trained):
  for set in $SETS; do
    # 2. Train.
    : > "$OUT/jobs/stage2-$set"
    for seed in $SEEDS; do
      for i in "${!LABELS[@]}"; do
        dir="$(model_dir "$set" "${LABELS[$i]}" "$seed")"
        if [[ $set == sim ]]; then data=(--data "$SIM"); else data=(--data "$JACKAL" --train-scenes grass gravel mulch); fi
        # shellcheck disable=SC2086
        echo "train-$set-${LABELS[$i]}-seed$seed $(q "$TERRAFE" train --model "${KINDS[$i]}" "${data[@]}" --out "$dir" --preset quick --steps "$STEPS" --seed "$seed" --threads 1 --quiet ${FLAGS[$i]})" >> "$OUT/jobs/stage2-$set"
      done
    done
    run_stage "$OUT/jobs/stage2-$set" || true   # a failed training leaves its label out; the rest goes on

    # 3. One-step eval and k-step of the models that trained.
    : > "$OUT/jobs/stage3-$set"
    read -r -a data <<<"$(set_data "$set")"
    read -r -a scenes <<<"$(set_scenes "$set")"
    models=(); labels=()
    for i in "${!LABELS[@]}"; do
      for seed in $SEEDS; do
        [[ -e "$OUT/jobs/train-$set-${LABELS[$i]}-seed$seed.done" ]] || continue
        models+=("$(model_dir "$set" "${LABELS[$i]}" "$seed")"); labels+=("${LABELS[$i]}")
      done
    done
    [[ ${#models[@]} -gt 0 ]] || continue
    mkdir -p "$OUT/eval"
    echo "eval-$set-n${#models[@]} $(q "$TERRAFE" eval --model "${models[@]}" --label "${labels[@]}" --data "${data[@]}" --seed 0 --out "$OUT/eval/$set.csv" --quiet)" >> "$OUT/jobs/stage3-$set"
    for protocol in preceding elsewhere; do
      for i in "${!LABELS[@]}"; do
        m=()
        for seed in $SEEDS; do
          [[ -e "$OUT/jobs/train-$set-${LABELS[$i]}-seed$seed.done" ]] && m+=("$(model_dir "$set" "${LABELS[$i]}" "$seed")")
        done
        [[ ${#m[@]} -gt 0 ]] || continue
        l=(); for _ in "${m[@]}"; do l+=("${LABELS[$i]}"); done
        est=(); [[ ${KINDS[$i]} != node ]] && est=(--estimators ls rollout)
        echo "kstep-$set-$protocol-${LABELS[$i]}-n${#m[@]} $(q "$TERRAFE" kstep --model "${m[@]}" --label "${l[@]}" --data "${data[@]}" --scenes "${scenes[@]}" --examples-from "$protocol" --rollouts "$WINDOWS" --seed 0 "${est[@]}" --out "$OUT/kstep/$set-$protocol/${LABELS[$i]}-n${#m[@]}" --quiet)" >> "$OUT/jobs/stage3-$set"
      done
    done
    run_stage "$OUT/jobs/stage3-$set" || true
  done
fi

# 4. The table.
python3 "$here/issue13_table.py" "$OUT" --labels "${LABELS[@]}" --sets $SETS > "$OUT/table.md.tmp" && mv "$OUT/table.md.tmp" "$OUT/table.md"
echo "wrote $OUT/table.md"

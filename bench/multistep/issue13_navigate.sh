#!/usr/bin/env bash
# Issue 13's closed loop: FE models (e.g. one-step vs 10-step loss) through `terrafe navigate`
# on the ice forest and the mixed pavement/ice world, paired seeds, one job per (world, seed)
# running every model on that layout; resumable; then nav_table.md (collisions, time to goal).
#
# Usage: bench/multistep/issue13_navigate.sh OUT --model LABEL=DIR [--model LABEL=DIR ...] [options]
#   --worlds "forest mixed"   worlds (default both), terrain of the forest / of the mixed world's
#   --terrain scene1          bands (default scene1, ice)
#   --seeds "100 ... 119"     trial seeds (default 100-119), run in this order, all worlds per seed
#   --samples K --horizon T   MPPI size (default 256 and 60, as reproduce's navigate stage)
#   --terrafe BIN             terrafe binary (default: build/apps/terrafe/terrafe of this checkout)
#   --jobs N                  processes at once (default 1); each runs --threads 1 under nice -n 10
#   --slots DIR               share DIR/slot* locks with issue13_table.sh (see there)
#   --config FILE             controller YAML passed to every navigate (e.g. another online
#                             ridge_lambda; configs/controller.yaml lists every key)
#   --table-only              only rebuild nav_table.md
# Every model uses the controller's defaults (FE: RLS adaptation from the model's own prior).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
[[ $# -ge 1 ]] || { sed -n '2,16p' "$0"; exit 2; }
OUT="$1"; shift
TERRAFE="$root/build/apps/terrafe/terrafe"
WORLDS="forest mixed"; TERRAIN=scene1; SEEDS="$(seq -s ' ' 100 119)"; K=256; T=60; JOBS=1; SLOTS=""; TABLE_ONLY=0; CONFIG=""
MODELS=(); LABELS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --model) LABELS+=("${2%%=*}"); MODELS+=("${2#*=}"); shift 2 ;;
    --worlds) WORLDS="$2"; shift 2 ;;
    --terrain) TERRAIN="$2"; shift 2 ;;
    --seeds) SEEDS="$2"; shift 2 ;;
    --samples) K="$2"; shift 2 ;;
    --horizon) T="$2"; shift 2 ;;
    --terrafe) TERRAFE="$2"; shift 2 ;;
    --jobs) JOBS="$2"; shift 2 ;;
    --slots) SLOTS="$2"; shift 2 ;;
    --config) CONFIG="$(cd "$(dirname "$2")" && pwd)/$(basename "$2")"; shift 2 ;;
    --table-only) TABLE_ONLY=1; shift ;;
    *) echo "unknown option '$1'" >&2; exit 2 ;;
  esac
done
[[ ${#MODELS[@]} -gt 0 ]] || { echo "give at least one --model LABEL=DIR" >&2; exit 2; }
mkdir -p "$OUT/jobs"
OUT="$(cd "$OUT" && pwd)"
if [[ -n "$SLOTS" ]]; then SLOTS="$(cd "$SLOTS" && pwd)"; fi
if [[ $TABLE_ONLY -eq 0 ]]; then   # the running instance's record stays as it is
  {
    echo "date: $(date -u +%FT%TZ)"; echo "terrafe: $TERRAFE"; echo "git: $(git -C "$root" rev-parse HEAD 2>/dev/null || echo unknown)"
    echo "worlds: $WORLDS, terrain: $TERRAIN, seeds: $SEEDS"; echo "navigate: --samples $K --horizon $T --threads 1 --trials 1 (defaults otherwise)"
    if [[ -n "$CONFIG" ]]; then echo "controller config: $CONFIG"; sed 's/^/  | /' "$CONFIG"; fi
    for i in "${!LABELS[@]}"; do echo "model ${LABELS[$i]}: ${MODELS[$i]}"; done
  } > "$OUT/run_config.txt"
fi

source "$here/jobs.sh"
export -f run_job acquire_slot
export OUT SLOTS
q() { printf '%q ' "$@"; }

if [[ $TABLE_ONLY -eq 0 ]]; then
  : > "$OUT/jobs/list"
  model_args=(); for m in "${MODELS[@]}"; do model_args+=(--model "$m"); done
  if [[ -n "$CONFIG" ]]; then model_args+=(--config "$CONFIG"); fi
  for seed in $SEEDS; do
    for world in $WORLDS; do
      echo "nav-$world-s$seed $(q "$TERRAFE" navigate --world "$world" --terrain "$TERRAIN" "${model_args[@]}" --label "${LABELS[@]}" \
        --trials 1 --seed "$seed" --samples "$K" --horizon "$T" --threads 1 --out "$OUT/nav/$world/s$seed" --quiet)" >> "$OUT/jobs/list"
    done
  done
  xargs -P "$JOBS" -d '\n' -n 1 bash -c 'eval "run_job $1"' _ < "$OUT/jobs/list" || true
fi

python3 - "$OUT" "$TERRAIN" "${LABELS[@]}" > "$OUT/nav_table.md.tmp" <<'PY'
import csv, glob, os, sys
out, terrain, labels = sys.argv[1], sys.argv[2], sys.argv[3:]
lines = ["# Closed loop (terrafe navigate)", "", "```", open(os.path.join(out, "run_config.txt")).read().rstrip(), "```", ""]
for world in sorted(os.listdir(os.path.join(out, "nav"))) if os.path.isdir(os.path.join(out, "nav")) else []:
    rows = {}  # label -> seed -> row
    for p in glob.glob(os.path.join(out, "nav", world, "s*", "*", "*", "trials.csv")):
        label = os.path.basename(os.path.dirname(p))
        for r in csv.DictReader(open(p)):
            rows.setdefault(label, {})[int(r["seed"])] = r
    common = sorted(set.intersection(*[set(rows.get(l, {})) for l in labels]))
    lines += [f"## {world} ({terrain}), paired seeds: {', '.join(map(str, common)) or 'none'} ({len(common)} trials each)", ""]
    lines += ["| model | trials | completed | collision-free | waypoints | collisions (total) | mean time to goal (s, completed) | mean MPPI step (ms, under load) |",
              "|---|---|---|---|---|---|---|---|"]
    for l in labels:
        t = [rows[l][s] for s in common]
        if not t: continue
        done = [r for r in t if r["completed"] in ("1", "true")]
        free = sum(int(r["collisions"]) == 0 for r in t)
        wp = sum(int(r["waypoints_reached"]) for r in t); wpt = sum(int(r["num_waypoints"]) for r in t)
        col = sum(int(r["collisions"]) for r in t)
        tg = sum(float(r["time_s"]) for r in done) / len(done) if done else float("nan")
        ms = sum(float(r["mean_step_ms"]) for r in t) / len(t)
        lines.append(f"| {l} | {len(t)} | {len(done)} | {free} | {wp}/{wpt} | {col} | {tg:.1f} | {ms:.0f} |")
    lines += ["", "Per seed: collisions, time (s), end reason.", "", "| seed | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for s in common:
        lines.append(f"| {s} | " + " | ".join(f"{rows[l][s]['collisions']}, {float(rows[l][s]['time_s']):.1f}, {rows[l][s]['end_reason']}" for l in labels) + " |")
    lines.append("")
print("\n".join(lines))
PY
mv "$OUT/nav_table.md.tmp" "$OUT/nav_table.md"
echo "wrote $OUT/nav_table.md"

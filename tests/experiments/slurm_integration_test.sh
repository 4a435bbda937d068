#!/usr/bin/env bash
# Integration test of the Slurm executor on a real single-node Slurm (scripts/slurm-local):
#  1. a tiny reproduce (every job kind: collect per scene, train per model x seed, eval, adapt,
#     kstep, timelapse, navigate per model, gathers, report) with --executor local --jobs 2
#  2. the same through Slurm (job arrays, afterok dependencies), the driver killed (SIGKILL)
#     once the train array is queued; a rerun must adopt the jobs still queued or running,
#     finish, and give byte-identical result files (SHA-256) to the local executor's; no job
#     may have started twice (one run through Slurm to keep the test short)
# Exit 77 (ctest: skipped) only where Slurm cannot start here: not root, munge/slurm missing.
# Usage: slurm_integration_test.sh TERRAFE_BINARY SOURCE_DIR
set -euo pipefail
terrafe=$(realpath "$1")
src=$(realpath "$2")
slurm_local=$src/scripts/slurm-local

if [[ $(id -u) -ne 0 ]]; then echo "SKIPPED: Slurm needs root here (slurmd runs the jobs)"; exit 77; fi
PATH=$PATH:/usr/sbin
for exe in munged slurmctld slurmd sbatch squeue; do
  command -v "$exe" >/dev/null || { echo "SKIPPED: $exe not installed (scripts/install-deps: slurm-wlm, munge)"; exit 77; }
done

work=$(mktemp -d /tmp/terrafe-slurm-test.XXXXXX)
driver_pid=
cleanup() {
  [[ -n $driver_pid ]] && kill -9 "$driver_pid" 2>/dev/null || true
  if [[ -n ${SLURM_CONF:-} ]]; then scancel --user="$(id -un)" 2>/dev/null || true; fi
  "$slurm_local" down "$work/slurm" >/dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 1' INT TERM

set +e
up=$("$slurm_local" up "$work/slurm")
rc=$?
set -e
if [[ $rc -eq 3 ]]; then echo "SKIPPED: Slurm cannot start here"; exit 77; fi
[[ $rc -eq 0 ]] || { echo "FAIL: scripts/slurm-local up failed"; exit 1; }
eval "$up"

# The smallest sizes that still run every job kind.
cat >"$work/tiny.json" <<'EOF'
{"minutes_per_scene": 0.5, "seeds": [0, 1], "trainer_preset": "smoke", "train_steps": 6, "eval_every": 3,
 "eval_examples": 20, "adapt_windows": [2, 5], "adapt_max_queries": 50, "kstep_horizon_steps": 10,
 "kstep_rollouts": 4, "nav_trials": 2, "nav_trials_per_job": 1, "nav_samples": 16, "nav_horizon": 8, "nav_max_time_s": 2.0,
 "nav_models": ["fe", "unicycle"], "nav_precision": "fp32", "threads": 1}
EOF
cat >"$work/slurm.yaml" <<'EOF'
defaults: {cpus: 1, mem: 600M, time: "00:10:00"}
max_retries: 1
EOF

# The result files and their SHA-256: logs, weights, tables. Left out: figures, the report's
# prose, stage records (wall times), timing columns (trials.csv's step times), optimizer zips.
hashes() {
  (cd "$1" && find logs models eval adapt kstep navigate -type f \
     \( -name odom.csv -o -name cmd_vel.csv -o -name 'weights-*.bin' -o -name one_step.csv -o -name one_step.summary.csv \
        -o -name adapt_curve.csv -o -name kstep.csv \) -print0 | sort -z | xargs -0 sha256sum
   # closed-loop trials without the MPPI step times (columns 18-19), training curves without wall_s
   for f in $(find navigate -name trials.csv | sort); do echo "$(cut -d, -f1-17,20- "$f" | sha256sum | cut -c1-64)  $f (no step times)"; done
   for f in models/*/metrics.csv; do echo "$(cut -d, -f1,3- "$f" | sha256sum | cut -c1-64)  $f (no wall_s)"; done)
}

start=$(date +%s)
echo "== local executor, 2 jobs"
"$terrafe" reproduce --config "$work/tiny.json" --out "$work/local" --jobs 2 -q >"$work/local.log" 2>&1 ||
  { tail -30 "$work/local.log"; echo "FAIL: local run"; exit 1; }
hashes "$work/local" >"$work/local.sha"
[[ $(wc -l <"$work/local.sha") -ge 20 ]] || { cat "$work/local.sha"; echo "FAIL: too few result files"; exit 1; }

echo "== slurm executor, driver killed mid-run"
"$terrafe" reproduce --config "$work/tiny.json" --out "$work/kill" --executor slurm --slurm-config "$work/slurm.yaml" \
  --poll 1 >"$work/kill1.log" 2>&1 &
driver_pid=$!
# Kill once the train array is queued (collect is submitted before it).
for _ in $(seq 600); do
  grep -q "train job(s) as Slurm array" "$work/kill1.log" 2>/dev/null && break
  kill -0 "$driver_pid" 2>/dev/null || break
  sleep 0.2
done
grep -q "train job(s) as Slurm array" "$work/kill1.log" || { cat "$work/kill1.log"; echo "FAIL: train never submitted"; exit 1; }
kill -9 "$driver_pid"
wait "$driver_pid" 2>/dev/null || true
driver_pid=
queued=$(squeue -h | wc -l)
echo "   driver killed with $queued Slurm job(s) still queued or running"
"$terrafe" reproduce --config "$work/tiny.json" --out "$work/kill" --executor slurm --slurm-config "$work/slurm.yaml" \
  --poll 1 >"$work/kill2.log" 2>&1 || { tail -30 "$work/kill2.log"; echo "FAIL: rerun after the kill"; exit 1; }
hashes "$work/kill" >"$work/kill.sha"
diff "$work/local.sha" "$work/kill.sha" || { echo "FAIL: Slurm results (after the kill) differ from the local executor's"; exit 1; }
echo "   $(wc -l <"$work/local.sha") result files identical to the local executor's"
if [[ $queued -gt 0 ]]; then
  grep -q "^adopted " "$work/kill2.log" || { cat "$work/kill2.log"; echo "FAIL: the rerun adopted nothing"; exit 1; }
fi
# No job started twice: one line per start in jobs/<id>/starts.
dups=0
for starts in "$work"/kill/jobs/*/starts; do
  n=$(wc -l <"$starts")
  if [[ $n -ne 1 ]]; then echo "   $(basename "$(dirname "$starts")") started $n times"; dups=1; fi
done
[[ $dups -eq 0 ]] || { echo "FAIL: duplicate job starts after the driver was killed"; exit 1; }
echo "   rerun: $(grep -c '^adopted ' "$work/kill2.log") job(s) adopted, $(ls "$work"/kill/jobs/*/starts | wc -l) jobs each started once"
echo "PASS ($(( $(date +%s) - start )) s)"

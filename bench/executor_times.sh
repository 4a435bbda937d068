#!/bin/bash
# Wall time of the Slurm integration test's tiny reproduce (tests/experiments/slurm_integration_test.sh:
# its config and its result-file hashes) through --executor local --jobs 1, --jobs 2 and Slurm
# (scripts/slurm-local); prints one line per executor with the hash of the results, which must agree.
set -euo pipefail
src="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"; terrafe=$src/build/apps/terrafe/terrafe; slurm_local=$src/scripts/slurm-local
PATH=$PATH:/usr/sbin
work="${1:?usage: bench/executor_times.sh WORK_DIR (a new or empty folder; as root, with slurm-wlm and munge)}"
if [[ -d "$work" && -n "$(ls -A "$work")" ]]; then echo "$work is not empty: give a new folder" >&2; exit 2; fi
mkdir -p "$work"; work="$(cd "$work" && pwd)"
up=$("$slurm_local" up "$work/slurm"); eval "$up"
trap '"$slurm_local" down "$work/slurm" >/dev/null 2>&1 || true' EXIT
sed -n '/^cat >"\$work\/tiny.json"/,/^EOF/p' $src/tests/experiments/slurm_integration_test.sh | sed '1d;$d' > "$work/tiny.json"
printf 'defaults: {cpus: 1, mem: 600M, time: "00:10:00"}\nmax_retries: 1\n' > "$work/slurm.yaml"
eval "$(sed -n '/^hashes() {/,/^}/p' $src/tests/experiments/slurm_integration_test.sh)"
for mode in jobs1 jobs2 slurm; do
  case $mode in
    jobs1) args=(--jobs 1);; jobs2) args=(--jobs 2);; slurm) args=(--executor slurm --slurm-config "$work/slurm.yaml");;
  esac
  t0=$(date +%s.%N)
  "$terrafe" reproduce --config "$work/tiny.json" --out "$work/$mode" "${args[@]}" -q > "$work/$mode.log" 2>&1
  t1=$(date +%s.%N)
  hashes "$work/$mode" > "$work/$mode.sha"
  echo "$mode wall_s=$(echo "$t1 - $t0" | bc) results=$(sha256sum < "$work/$mode.sha" | cut -c1-16) files=$(wc -l < "$work/$mode.sha") load=\"$(uptime | sed 's/.*load average: //')\""
done

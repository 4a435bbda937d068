# Shared by the bench/multistep scripts (sourced). run_job / acquire_slot (issue13_table.sh,
# issue13_navigate.sh): resumable jobs with per-job locks and optional process slots; they need
# OUT (jobs in $OUT/jobs) and SLOTS ("" for none). kstep_once (reg_tune.sh, reg_heldout.sh).

# Holds one of $SLOTS/slot* on fd 9 (released when the job's shell exits); no-op without --slots.
acquire_slot() {
  [[ -n "$SLOTS" ]] || return 0
  local f
  while true; do
    for f in "$SLOTS"/slot*; do
      [[ -e "$f" ]] || continue
      exec 9>>"$f"
      flock -n 9 && return 0
      exec 9>&-
    done
    sleep 5
  done
}
# One job: name, then the command. Skips a finished job; the log keeps stdout and stderr.
run_job() {
  local name="$1"; shift
  local done="$OUT/jobs/$name.done" log="$OUT/jobs/$name.log"
  [[ -e "$done" ]] && return 0
  exec 8>>"$OUT/jobs/$name.lock"; flock 8   # another instance running this job: wait for it
  [[ -e "$done" ]] && return 0
  acquire_slot
  [[ -e "$done" ]] && return 0   # finished by another instance while this one waited
  echo "[$(date -u +%T)] start $name"
  local rc=0
  nice -n 10 "$@" >"$log" 2>&1 || rc=$?
  [[ $rc -eq 0 ]] && touch "$done"
  # Free the slot, then give the other scripts' waiters (they poll every 5 s) a turn at it.
  if [[ -n "$SLOTS" ]]; then exec 9>&-; sleep 6; fi
  if [[ $rc -eq 0 ]]; then
    echo "[$(date -u +%T)] done  $name"
  else
    echo "[$(date -u +%T)] FAILED $name (see $log)"; return 1
  fi
}
# One `terrafe kstep` run into DIR unless DIR/kstep_summary.csv says it finished: TERRAFE, a
# title for the progress line, DIR, then kstep's arguments (without --out). Log: DIR.log.
kstep_once() {
  local title="$1" dir="$2"; shift 2
  [[ -e "$dir/kstep_summary.csv" ]] && return 0
  mkdir -p "$(dirname "$dir")"
  echo "== $title ($(date -u +%T), $(uptime | sed 's/.*load/load/'))"
  nice -n 10 "$TERRAFE" kstep "$@" --out "$dir" --quiet > "$dir.log" 2>&1 || { echo "failed: see $dir.log" >&2; exit 1; }
}

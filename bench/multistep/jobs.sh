# Shared by issue13_table.sh and issue13_navigate.sh (sourced): resumable jobs with per-job
# locks and optional process slots. Needs OUT (jobs in $OUT/jobs) and SLOTS ("" for none).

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

#!/bin/sh
# `terrafe navigate` with out-of-range options: exit 2, one error line naming the field
# on stderr, nothing on stdout, no output folder. Usage: cli_navigate_ranges_test.sh TERRAFE
set -u
terrafe="$1"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0
check() {  # check FIELD_TEXT ARGS...
  expect="$1"
  shift
  "$terrafe" navigate --out "$work/out" "$@" >"$work/stdout" 2>"$work/stderr"
  rc=$?
  if [ "$rc" -ne 2 ]; then echo "FAIL ($*): exit $rc, want 2"; failures=$((failures + 1)); fi
  if [ -s "$work/stdout" ]; then echo "FAIL ($*): stdout not empty:"; cat "$work/stdout"; failures=$((failures + 1)); fi
  if [ "$(wc -l <"$work/stderr")" -ne 1 ] || ! grep -qF "$expect" "$work/stderr"; then
    echo "FAIL ($*): stderr should be one line with '$expect':"; cat "$work/stderr"; failures=$((failures + 1))
  fi
  if [ -e "$work/out" ]; then echo "FAIL ($*): created $work/out"; failures=$((failures + 1)); fi
}
check "NavigationOptions.max_time_s = 1e+10" --max-time 1e10
check "NavigationOptions.trials = 0" --trials 0
check "MppiOptions.num_samples = 0" --samples 0
printf '{"dt_s": 1e-300}\n' >"$work/tiny_dt.json"
check "MppiOptions.dt_s = 1e-300" --mppi "$work/tiny_dt.json"
printf '{"num_iterations": 100000}\n' >"$work/iterations.json"
check "MppiOptions.num_iterations = 100000" --mppi "$work/iterations.json"
printf '{"dt_s": 0.0001}\n' >"$work/small_dt.json"
check "max_time_s / mppi.dt_s = 1e+08" --mppi "$work/small_dt.json" --max-time 10000
[ "$failures" -eq 0 ] && echo "all range checks exit 2 before any output"
exit "$failures"

#!/usr/bin/env bash
# `make test`: the whole suite in about the wall time of its real-time half.
#
# tests/unit is pure computation (about 360 CPU-s); the rest starts real processes and
# Zenoh sessions on the wall clock and uses under one of the two cores on average
# (72 % of one core over 345 s, measured 2026-12-20), waiting on timers most of the
# time. So the unit tests run beside it under SCHED_IDLE: the kernel gives them only
# the CPU nothing else wants and preempts them as soon as an agent process wakes, so
# the real-time tests see the same machine as when they ran alone. (Run them one
# after the other, on a loaded machine agents miss deadlines and brake, which is a
# different test.) The unit log is printed when both are done.
#
# Usage: tests/suite.sh PYTHON JOBS
set -uo pipefail
py=${1:?python}
jobs=${2:-2}
mkdir -p runs
log=runs/unit-tests.log

idle=()
if command -v chrt >/dev/null 2>&1 && chrt --idle 0 true 2>/dev/null; then
  idle=(chrt --idle 0)
elif command -v nice >/dev/null 2>&1; then
  idle=(nice -n 19)
fi

# its own cache dir: two pytest sessions must not rewrite one lastfailed file
"${idle[@]}" "$py" -m pytest -q -n "$jobs" -o cache_dir=.pytest_cache/unit tests/unit \
  >"$log" 2>&1 &
upid=$!
# Ctrl-C or a kill of make must not leave the unit run behind (a background job of a
# non-interactive shell ignores SIGINT)
trap 'kill -TERM "$upid" 2>/dev/null; wait "$upid" 2>/dev/null; exit 130' INT TERM
echo "tests/unit: running beside the rest at idle priority (${idle[*]:-no idle class}); log in $log"

"$py" -m pytest -q --ignore=tests/unit
rest=$?

wait "$upid"
unit=$?
trap - INT TERM
echo
echo "==== tests/unit ($log) ===="
cat "$log"
echo "tests/unit: exit $unit; the rest: exit $rest"
test "$unit" -eq 0 && test "$rest" -eq 0

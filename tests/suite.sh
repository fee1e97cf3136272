#!/usr/bin/env bash
# `make test`: the whole suite in about the wall time of its real-time half.
#
# tests/unit is pure computation (309 s in one process on 2026-12-20, fourth session,
# after the simulator's speed-ups; its three slowest tests 36, 31 and 19 s); the rest
# starts real processes and Zenoh sessions on the wall clock and uses under one of the
# two cores on average (72 % of one core over 345 s, measured 2026-12-20), waiting on
# timers most of the time. So the unit tests run beside it under SCHED_IDLE: the kernel gives them only
# the CPU nothing else wants and preempts them as soon as an agent process wakes, so
# the real-time tests see the same machine as when they ran alone. (That is why the
# two halves used to run one after the other: on a loaded machine agents miss
# deadlines and brake, which is a different test.) Nothing in tests/unit may time
# the wall clock: starved for a moment, it reads late (the agent's wait and the health
# probe live in tests/integration for that, and tests/unit/conftest.py turns off
# Hypothesis's per-example deadline). The unit log is printed when both are done.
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

# Job control: each half runs in its own process group, with SIGINT not ignored (a
# background job of a plain script ignores it), so that a Ctrl-C or a kill of this
# script can be forwarded as SIGINT and pytest tears its fixtures down (agent
# processes, namespaces) instead of leaving them behind. The script waits for both:
# bash runs a trap only between commands, so a foreground pytest would have held off
# a SIGTERM until it ended.
set -m
upid=
rpid=
stop() {
  for p in $rpid $upid; do kill -INT -- "-$p" 2>/dev/null; done
  for _ in $(seq 60); do  # 30 s for the teardown, then no more waiting
    alive=0
    for p in $rpid $upid; do kill -0 -- "-$p" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && break
    sleep 0.5
  done
  for p in $rpid $upid; do kill -KILL -- "-$p" 2>/dev/null; done
  exit "$1"
}
trap 'stop 130' INT
trap 'stop 143' TERM

# its own cache dir: two pytest sessions must not rewrite one lastfailed file; worksteal,
# so that the last long tests are shared out as workers free up (one run each,
# 2026-12-20: the unit half 528 s with the default scheduling, 490 s with it)
"${idle[@]}" "$py" -m pytest -q -n "$jobs" --dist worksteal -o cache_dir=.pytest_cache/unit tests/unit \
  </dev/null >"$log" 2>&1 &
upid=$!
echo "tests/unit: running beside the rest at idle priority (${idle[*]:-no idle class}); log in $log"

"$py" -m pytest -q --ignore=tests/unit </dev/null &
rpid=$!
wait "$rpid"
rest=$?
rpid=

wait "$upid"
unit=$?
upid=
trap - INT TERM
echo
echo "==== tests/unit ($log) ===="
cat "$log"
echo "tests/unit: exit $unit; the rest: exit $rest"
test "$unit" -eq 0 && test "$rest" -eq 0

"""tests/unit: pure computation, run by `make test` at idle priority beside the
real-time tests (tests/suite.sh)."""

from __future__ import annotations

from hypothesis import settings

# No per-example deadline: at idle priority a process can be starved for a moment, and
# Hypothesis's default 200 ms deadline then fails an example for being late, not wrong.
# (Speed is measured by `make bench`, never by a timed assertion.)
settings.register_profile("zfleet-unit", deadline=None)
settings.load_profile("zfleet-unit")

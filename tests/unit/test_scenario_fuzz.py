"""The scenario validator against junk in every field: each value is refused with a
ScenarioError whose problems lead to the field (at it, in its entry, or quoting it), or
accepted, and then the scenario is runnable: whole, bounded step counts and poses the
wire carries (and, slow, the extreme ones run without numpy overflows). Never another
exception.

Found this way (2026-12-23): `sim.control_period`, `sim.duration` or
`sim.record_every` of 1e308 overflowed a step count (OverflowError instead of exit 2),
a control period longer than the run took 1e8 integration steps in one period, and
starts or obstacles at 1e308 m made the safety record's squared distances overflow.
"""

from __future__ import annotations

import copy
import re
import warnings
from collections.abc import Iterator
from typing import Any

import pytest

from protocol import wire
from protocol.scenario import ScenarioError, load_scenario, parse_scenario

JUNK: list[Any] = [
    "x", "", "A", "B", -1, 0, 3, -0.0, 0.5, 1e-300, 1e308, -1e308, float("nan"),
    float("inf"), -float("inf"), 10**30, -(10**30), True, False, [], [1], [1, 2], [1, 2, 3],
    [1, 2, 3, 4], ["a", "b"], [float("nan"), 0], [1e308, 1e308], [1e308, 0, 0], [None], {},
    {"a": 1}, [[1, 2]],
]
# the accepted ones among these are run: values at the edge of what is meaningful
EXTREME: list[Any] = [1e-300, 10**30, -(10**30), 1e6, -1e6, [1e6, 1e6, 0.0], [0.0, 0.0, 1e308],
                      [1e308, 0.0, 0.0], [1e308, 1e308]]


def _base() -> dict[str, Any]:
    """One scenario with every kind of table: class-A and class-B, obstacles, a burst
    channel and faults of each shape (paper-static's scale, so the obstacles fit)."""
    d = load_scenario("paper-static").to_dict()
    d["sim"]["duration"] = 0.3
    d["agents"].append({"id": "b01", "class": "B", "start": [0.3, 0.3, 3.0], "speed": 0.05,
                        "turn_rate": 0.1})
    d["channel"].update({"delay": 0.01, "jitter": 0.01, "loss": 0.1,
                         "burst": {"p_good_bad": 0.1, "p_bad_good": 0.3, "loss_bad": 0.9}})
    d["faults"] = [{"at": 0.1, "kind": "pause", "targets": ["a01"], "duration": 0.1},
                   {"at": 0.1, "kind": "degrade", "targets": ["a01"], "duration": 0.1,
                    "channel": {"loss": 0.5}}]
    return d


def _leaves(d: Any, path: tuple = ()) -> Iterator[tuple]:
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, (*path, i))
    if path:
        yield path


def _with(d: dict[str, Any], path: tuple, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(d)
    t = out
    for p in path[:-1]:
        t = t[p]
    t[path[-1]] = value
    return out


def _dotted(path: tuple) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else ("." if i else "") + p
                   for i, p in enumerate(path))


def _names(path: tuple, problems: list[tuple[str, str]]) -> bool:
    """Whether the problems lead a reader to the changed field: one is at the field (or
    around or inside it), at a sibling in its entry (a class-A given a speed), or names
    the field or its entry in its message (d_m < d_r < d_c, obstacles[2] and [5]
    overlapping, an id faults still refer to)."""
    where = _dotted(path)
    entry = _dotted(path[:-1]) if len(path) > 1 else ""
    key = next((p for p in reversed(path) if isinstance(p, str)), "")
    for p, m in problems:
        if p.startswith(where) or where.startswith(p):
            return True
        if "[" in entry and (p.startswith(entry) or entry.split(".")[0] in m):
            return True
        # (the field as the message quotes it: "d_r=1e+30", "u_max = 1e-300")
        if re.search(rf"\b{re.escape(key)}\s*[=<>]", m) or (key == "id" and "unknown agent" in m):
            return True
    return len(path) == 1  # a whole table replaced: its defaults may break others


def _runnable(sc) -> None:
    """What an accepted scenario promises the runtimes: whole, bounded step counts
    (simulate and the world round these), and starts and goals the wire carries
    (zfleet run sends every pose in states and observations)."""
    sim = sc.sim
    assert sim.control_period <= sim.duration
    for span, step in ((sim.duration, sim.control_period), (sim.control_period, sim.dt),
                       (sim.record_every, sim.dt), (sim.duration, sim.dt)):
        n = round(span / step)  # (an OverflowError here was the 1e308 bug)
        assert 1 <= n <= 1e10, (span, step)  # every span holds a whole step at least
    for a in sc.agents:
        for pose in (a.start, a.goal) if a.goal else (a.start,):
            wire.encode(wire.State(a.id, 0, 0, 0.0, pose[0], pose[1], pose[2], 0.0, 0.0,
                                   False, False))


def _check(data: dict[str, Any], path: tuple):
    """Parse: the scenario, checked runnable, or None after a refusal that names the
    changed field."""
    try:
        sc = parse_scenario(data, "fuzz")
    except ScenarioError as e:
        assert e.problems and all(p and m for p, m in e.problems), e.problems
        assert _names(path, e.problems), (_dotted(path), e.problems)
        return None
    _runnable(sc)
    return sc


@pytest.mark.parametrize("value", JUNK, ids=repr)
def test_junk_in_any_field_is_refused_naming_it_or_accepted(value):
    base = _base()
    for path in _leaves(base):
        _check(_with(base, path, value), path)


def test_a_missing_field_is_refused_naming_it_or_defaulted():
    base = _base()
    for path in _leaves(base):
        d = copy.deepcopy(base)
        t = d
        for p in path[:-1]:
            t = t[p]
        del t[path[-1]]
        _check(d, path)


@pytest.mark.slow
def test_extreme_values_that_are_accepted_run_without_overflow():
    from world.sim import simulate

    base = _base()
    ran = 0
    for path in _leaves(base):
        for value in EXTREME:
            sc = _check(_with(base, path, value), path)
            if (sc is None or sc.sim.duration / sc.sim.dt > 100
                    or sc.sim.control_period > sc.sim.duration):
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # an overflow in numpy is an error here
                simulate(sc)
            ran += 1
    assert ran > 100

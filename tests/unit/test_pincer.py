"""Class-B pincers: class-A agents caught where several class-B paths cross.

Class-B agents yield to no one. When two or three close in from different
sides, every heading the field (19) offers closes on one of them, the speed
bounds (25) contradict each other and the paper's law stalls the agent where
their paths meet. A moving agent gets through (these pass); an agent parked at
its goal, where the paths meet, does not always (xfail, strict: the known
limitation of docs/reliability.md §3; three escape-steering variants were tried
on 2026-12-14 and each broke paper-20-classB on the ideal channel).
"""

from __future__ import annotations

import math
import tomllib

import pytest

from protocol.scenario import parse_scenario
from world.sim import simulate


def _pincer_toml(n_b: int, speed: float, parked: bool) -> str:
    """A class-A agent at (or on its way to) the origin, ``n_b`` class-B agents
    converging on the origin from evenly spread directions, arriving at ~14 s."""
    start = "[-3.0, 0.05, 0.0]" if parked else "[-6.0, 0.05, 0.0]"
    goal = "[0.0, 0.0]" if parked else "[6.0, 0.0]"
    lines = ['name = "pincer"', "[sim]", "duration = 40.0",
             "[[agents]]", 'id = "a01"', 'class = "A"', f"start = {start}", f"goal = {goal}"]
    r = 14.0 * speed
    for k in range(n_b):
        a = math.radians(30.0 + 360.0 * k / n_b)
        lines += ["[[agents]]", f'id = "b{k:02d}"', 'class = "B"',
                  f"start = [{r * math.cos(a):.4f}, {r * math.sin(a):.4f}, "
                  f"{math.atan2(-math.sin(a), -math.cos(a)):.4f}]", f"speed = {speed}"]
    return "\n".join(lines) + "\n"


PARKED = pytest.mark.xfail(strict=True, reason="a parked agent caught where 2-3 class-B "
                           "paths meet stalls and is hit (docs/reliability.md §3)")


@pytest.mark.parametrize(("n_b", "speed", "parked"), [
    (2, 0.2, False), (2, 0.3, False), (3, 0.2, False), (3, 0.3, False), (2, 0.2, True),
    pytest.param(2, 0.3, True, marks=PARKED), pytest.param(3, 0.2, True, marks=PARKED),
    pytest.param(3, 0.3, True, marks=PARKED)])
def test_a_pincer_of_class_b(n_b, speed, parked):
    sc = parse_scenario(tomllib.loads(_pincer_toml(n_b, speed, parked)), "pincer")
    s = simulate(sc).summary
    assert s["collisions"] == 0 and s["violations"] == 0, s["min_distance"]
    assert s["min_distance"]["AB"] > sc.params.d_m

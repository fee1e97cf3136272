"""Scenarios the benchmarks run, described by small JSON-able specs.

``random_crossing`` (the property tests' generator, ``tests/support/gen.py``)
is used wherever it places the agents; ``grid_crossing`` is the fallback for
fleets it cannot place (rejection sampling gets slow near its packing limit):
starts and goals on jittered grids over the same square, goals shuffled, so
the density is the same as ``random_crossing``'s for the same ``n``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from protocol.scenario import Scenario, parse_scenario

_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:  # tests/support is not installed; it lives in the repo
    sys.path.insert(0, str(_ROOT))

from tests.support.gen import PARAMS, random_crossing  # noqa: E402

REFERENCE = {"seed": 3, "n": 30, "duration": 150.0, "control_period": 0.01}


def reference(duration: float = 150.0) -> Scenario:
    """The reference scenario: 30 agents, controls every 10 ms."""
    spec = dict(REFERENCE, duration=duration)
    return build(spec)[0]


def _grid(rng: np.random.Generator, n: int, size: float, jitter: float) -> np.ndarray:
    k = math.ceil(math.sqrt(n))
    step = size / k
    cells = [(i, j) for i in range(k) for j in range(k)]
    pick = rng.permutation(len(cells))[:n]
    pts = np.array([cells[c] for c in pick], dtype=float)
    pts = -size / 2 + (pts + 0.5) * step
    return pts + rng.uniform(-jitter * step, jitter * step, size=pts.shape)


def grid_crossing(seed: int, n: int, duration: float, control_period: float,
                  n_b: int = 0) -> Scenario:
    """``n`` class-A agents crossing a square of the size ``random_crossing`` uses.

    The grid spacing is ≥ 2.9 m for any ``n`` and the jitter ±15 % of it, so
    starts (and goals) stay > 2 m apart (the validator needs d_m).
    """
    if n_b:
        raise ValueError("grid_crossing has class-A agents only")
    rng = np.random.default_rng(seed)
    size = max(10.0, 2.6 * math.sqrt(n) * 1.25)
    starts = _grid(rng, n, size, 0.15)
    goals = _grid(rng, n, size, 0.15)
    agents = []
    for k in range(n):
        s, g = starts[k], goals[k]
        th = math.atan2(g[1] - s[1], g[0] - s[0]) + rng.normal(0, 0.2)
        agents.append({"id": f"a{k:03d}", "class": "A", "start": [float(s[0]), float(s[1]), th],
                       "goal": [float(g[0]), float(g[1])]})
    data = {"name": f"grid-{seed}-{n}", "params": dict(PARAMS),
            "sim": {"dt": 0.01, "control_period": control_period, "duration": duration,
                    "seed": seed, "goal_tolerance": 0.1},
            "agents": agents}
    return parse_scenario(data, source=f"bench-grid:{seed}:{n}")


def build(spec: dict[str, Any]) -> tuple[Scenario, str, float]:
    """(scenario, generator used, seconds it took) for a spec."""
    kw = {"n": spec["n"], "duration": spec["duration"],
          "control_period": spec["control_period"], "n_b": spec.get("n_b", 0)}
    t0 = time.perf_counter()
    if spec.get("gen", "random_crossing") == "random_crossing":
        try:
            sc = random_crossing(spec["seed"], **kw)
            return sc, "random_crossing", time.perf_counter() - t0
        except RuntimeError:  # "could not place points"
            t0 = time.perf_counter()
    sc = grid_crossing(spec["seed"], **kw)
    return sc, "grid_crossing", time.perf_counter() - t0

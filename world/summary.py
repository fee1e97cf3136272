"""summary.json: the figures of one run, built the same way by the in-process
simulator and by the world process (interfaces.md §3 names every required key).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


class AgeStats:
    """Age of information at use, in a fixed 1 ms histogram (bounded memory)."""

    BIN = 0.001  # s
    NBINS = 20000  # 20 s; older ages land in the last bin

    def __init__(self) -> None:
        self.hist = [0] * self.NBINS
        self.n = 0
        self.max = 0.0

    def add(self, age: float) -> None:
        k = int(age / self.BIN + 0.5) if age > 0.0 else 0  # nearest ms
        if k >= self.NBINS:
            k = self.NBINS - 1
        self.hist[k] += 1
        self.n += 1
        if age > self.max:
            self.max = age

    def merge(self, other: AgeStats) -> None:
        for k, c in enumerate(other.hist):
            if c:
                self.hist[k] += c
        self.n += other.n
        self.max = max(self.max, other.max)

    def quantile(self, q: float) -> float:
        if self.n == 0:
            return 0.0
        target = q * self.n
        acc = 0
        for k, c in enumerate(self.hist):
            acc += c
            if acc >= target:
                return round(k * self.BIN, 6)
        return round(self.max, 6)


class Arrivals:
    """When each class-A agent got within tolerance of its goal (and stayed)."""

    def __init__(self, goals: np.ndarray, tolerance: float) -> None:
        self.goals = np.asarray(goals, dtype=float)[:, :2]
        self._gx = self.goals[:, 0].copy()
        self._gy = self.goals[:, 1].copy()
        self.tol = tolerance
        self.since = np.full(len(self.goals), np.nan)
        self.first = np.full(len(self.goals), np.nan)  # s, first within tolerance (kept)
        self.inside = np.zeros(len(self.goals), dtype=bool)
        self._key = self.inside.tobytes()

    def update(self, t: float, xy: np.ndarray) -> None:
        d = np.hypot(xy[:, 0] - self._gx, xy[:, 1] - self._gy)
        now_in = d <= self.tol
        # since is NaN exactly where inside is False, so nothing changes unless some
        # agent crossed the tolerance (most steps: skip the masked writes; comparing
        # the bytes is a tenth of numpy's != and any() on 30 agents)
        key = now_in.tobytes()
        if key == self._key:
            return
        self._key = key
        entered = now_in & ~self.inside
        self.since[entered] = t
        self.first[entered & np.isnan(self.first)] = t
        self.since[~now_in] = np.nan
        self.inside = now_in

    @property
    def count(self) -> int:
        return int(self.inside.sum())

    def time_to_converge(self) -> float | None:
        if len(self.inside) == 0 or not self.inside.all():
            return None
        return round(float(np.nanmax(self.since)), 6)


def _num(v: float | None, nd: int = 6) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), nd)


def build_summary(*, scenario: str, mode: str, duration: float, n_a: int, n_b: int,
                  safety: Mapping[str, Any], arrivals: Arrivals,
                  per_agent: Mapping[str, Mapping[str, float]],
                  messages: Mapping[str, Any], runtime: Mapping[str, Any],
                  extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Assemble summary.json; key order follows interfaces.md §3."""
    out: dict[str, Any] = {
        "scenario": scenario,
        "mode": mode,
        "duration": _num(duration),
        "agents": {"A": n_a, "B": n_b},
        "min_distance": dict(safety["min_distance"]),
        "collisions": int(safety["collisions"]),
        "violations": int(safety["violations"]),
        "converged": arrivals.count,
        "time_to_converge": arrivals.time_to_converge(),
        "per_agent": {k: {kk: _num(vv) for kk, vv in v.items()} for k, v in per_agent.items()},
        "messages": dict(messages),
        "runtime": dict(runtime),
    }
    if extra:
        out.update(extra)
    return out


def per_agent_table(ids: Sequence[str], final_dist: np.ndarray, min_dist: np.ndarray,
                    path: np.ndarray, first: np.ndarray | None = None
                    ) -> dict[str, dict[str, float | None]]:
    """interfaces.md §3's per-agent keys, and ``first_arrival`` (s, when the agent
    first came within tolerance of its goal, None if it never did) when ``first`` is
    given: with final_distance_to_goal it tells an agent that never got there from
    one pushed off its goal later."""
    out: dict[str, dict[str, float | None]] = {}
    for k, (i, fd, md, pl) in enumerate(zip(ids, final_dist, min_dist, path, strict=True)):
        row: dict[str, float | None] = {"final_distance_to_goal": float(fd),
                                        "min_distance": float(md), "path_length": float(pl)}
        if first is not None:
            row["first_arrival"] = None if math.isnan(first[k]) else float(first[k])
        out[i] = row
    return out


def write_summary(path: str | Path, summary: Mapping[str, Any]) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return p

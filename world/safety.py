"""The safety record: smallest distances, collisions and violations, measured on
true poses at every integration step. Used by the world process and by the
in-process simulator alike.

Definitions (interfaces.md §3): a collision is a distinct pair (A–A, A–B or
A–obstacle) that ever came closer than touching (2ϱ, or clearance < 0); a
violation is a distinct A–A or A–B pair that ever came closer than d_m. B–B
pairs are not counted: class-B agents do not avoid each other.

A class-A robot whose process a scenario fault has stopped (kill, or pause until
resume) avoids no one either: protocol.md reads a crashed class-A as "exactly a
class-B agent". So from the fault on, a pair of it and a class-B (or of two such
robots) is a B–B pair and is not counted; it is kept apart, in ``uncounted``, so
that a class-B driving into a dead robot is still reported. A pair of it and a
running class-A is counted as before: that one must avoid it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

_ALL_PAIRS_MAX = 160  # measured crossover with the cell list on this machine
_PY_PAIRS = 32  # up to this many close pairs, SafetyRecord.update works pair by pair
# Cell offsets that, with the cell itself, cover every neighbouring cell once.
_FORWARD = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))
_TRIU: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _triu(n: int) -> tuple[np.ndarray, np.ndarray]:
    if n not in _TRIU:
        _TRIU[n] = np.triu_indices(n, 1)
    return _TRIU[n]


def close_pairs(xs: np.ndarray, ys: np.ndarray, cutoff: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs (i < j) closer than ``cutoff``: indices I, J and distances D.

    Small fleets compare every pair at once (fewest numpy calls). Larger ones
    use a cell list: square cells of side ``cutoff``, so a close pair is in
    the same cell or in one of the 4 "forward" neighbouring cells; the cost
    grows with local density, not with N². Vectorised with sort/searchsorted.
    """
    n = xs.shape[0]
    if n < 2:
        e = np.empty(0, dtype=np.intp)
        return e, e, np.empty(0)
    if n <= _ALL_PAIRS_MAX:
        I, J = _triu(n)
        dx = xs[I] - xs[J]
        dy = ys[I] - ys[J]
        d = np.sqrt(dx * dx + dy * dy)
        keep = np.nonzero(d < cutoff)[0]
        return I[keep], J[keep], d[keep]
    cx = np.floor(xs / cutoff).astype(np.int64)
    cy = np.floor(ys / cutoff).astype(np.int64)
    cx -= cx.min()
    cy -= cy.min()
    m = int(cy.max()) + 3  # room for the dy = ±1 neighbours without wrapping
    key = cx * m + (cy + 1)
    order = np.argsort(key, kind="stable")
    skey = key[order]
    Is, Js = [], []
    for ddx, ddy in _FORWARD:
        target = skey + (ddx * m + ddy)
        lo = np.searchsorted(skey, target, side="left")
        hi = np.searchsorted(skey, target, side="right")
        if ddx == 0 and ddy == 0:
            lo = np.maximum(lo, np.arange(n) + 1)  # same cell: each pair once
        counts = hi - lo
        counts[counts < 0] = 0
        total = int(counts.sum())
        if total == 0:
            continue
        a = np.repeat(np.arange(n), counts)
        starts = np.repeat(lo - (np.cumsum(counts) - counts), counts)
        b = np.arange(total) + starts
        Is.append(order[a])
        Js.append(order[b])
    if not Is:
        e = np.empty(0, dtype=np.intp)
        return e, e, np.empty(0)
    ia = np.concatenate(Is)
    jb = np.concatenate(Js)
    dx = xs[ia] - xs[jb]
    dy = ys[ia] - ys[jb]
    d = np.sqrt(dx * dx + dy * dy)
    keep = d < cutoff
    ia = ia[keep]
    jb = jb[keep]
    return np.minimum(ia, jb), np.maximum(ia, jb), d[keep]


class SafetyRecord:
    """Accumulates the safety figures of one run."""

    def __init__(self, ids: Sequence[str], classes: Sequence[str], rho: float, d_m: float,
                 obstacles: Sequence[tuple[float, float, float]] = (),
                 cutoff: float | None = None) -> None:
        self.ids = list(ids)
        self.is_a = np.array([c == "A" for c in classes], dtype=bool)
        self._a = self.is_a.tolist()
        self._only_a = all(self._a)
        self.n = len(self.ids)
        self.rho = float(rho)
        self.d_m = float(d_m)
        self.cutoff = float(cutoff) if cutoff is not None else 2.0 * d_m
        self.obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.min_aa = math.inf
        self.min_ab = math.inf
        self.min_obstacle = math.inf
        self.per_agent_min = np.full(self.n, math.inf)
        # each pair with the first time (s) it came that near: a class-B hitting a
        # robot only after it was killed is told apart by it (bench/faults.py)
        self.collision_pairs: dict[tuple[str, str], float] = {}
        self.violation_pairs: dict[tuple[str, str], float] = {}
        self.first_collision: float | None = None
        self.first_violation: float | None = None
        self.last_d_aa = math.nan
        self.last_d_ab = math.nan
        self.steps = 0
        # Which bodies avoid (class-A with a running process), and the pairs in
        # which none does (module docstring), each with its first time that near.
        self._avoids = list(self._a)
        self._avoids_np = self.is_a.copy()
        self._stopped = False  # some class-A has stopped: the masks above differ
        self.min_uncounted = math.inf
        self.uncounted_violations: dict[tuple[str, str], float] = {}
        self.uncounted_collisions: dict[tuple[str, str], float] = {}

    def set_avoiding(self, k: int, avoids: bool) -> None:
        """Body ``k`` (class-A) stops avoiding (its process was killed or paused) or
        avoids again (resumed, restarted)."""
        if not self._a[k]:
            raise ValueError(f"set_avoiding: {self.ids[k]} is class-B, which never avoids")
        self._avoids[k] = bool(avoids)
        self._avoids_np[k] = bool(avoids)
        self._stopped = not all(self._avoids[i] for i in range(self.n) if self._a[i])

    def update(self, t: float, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measure one instant; returns the close pairs (I, J, D) for reuse."""
        xs = poses[:, 0]
        ys = poses[:, 1]
        self.steps += 1
        I, J, D = close_pairs(xs, ys, self.cutoff)
        d_aa = d_ab = math.nan
        if 0 < D.size <= _PY_PAIRS:
            d_aa, d_ab = self._few(t, I.tolist(), J.tolist(), D.tolist())
        elif D.size:
            ai = self.is_a[I]
            aj = self.is_a[J]
            aa = ai & aj
            ab = ai ^ aj
            if self._stopped:
                avoid = self._avoids_np[I] | self._avoids_np[J]
                silent = ~avoid & (ai | aj)
                if silent.any():
                    for i, j, d in zip(I[silent].tolist(), J[silent].tolist(),
                                       D[silent].tolist(), strict=True):
                        self._uncounted(t, i, j, d)
                aa &= avoid
                ab &= avoid
            if aa.any():
                d_aa = float(D[aa].min())
                self.min_aa = min(self.min_aa, d_aa)
            if ab.any():
                d_ab = float(D[ab].min())
                self.min_ab = min(self.min_ab, d_ab)
            counted = aa | ab
            if counted.any():
                np.minimum.at(self.per_agent_min, I[counted], D[counted])
                np.minimum.at(self.per_agent_min, J[counted], D[counted])
                bad = counted & (D < self.d_m)
                if bad.any():
                    self._mark(t, I[bad].tolist(), J[bad].tolist(), D[bad].tolist())
        self.last_d_aa = d_aa
        self.last_d_ab = d_ab
        if self.obstacles.size:
            a = np.nonzero(self.is_a)[0]
            dx = xs[a, None] - self.obstacles[None, :, 0]
            dy = ys[a, None] - self.obstacles[None, :, 1]
            clear = np.sqrt(dx * dx + dy * dy) - self.obstacles[None, :, 2] - self.rho
            m = float(clear.min())
            self.min_obstacle = min(self.min_obstacle, m)
            if m < 0.0:
                for ia, io in zip(*np.nonzero(clear < 0.0), strict=True):
                    self.collision_pairs.setdefault((self.ids[a[ia]], f"obstacle{io}"), t)
                if self.first_collision is None:
                    self.first_collision = t
        return I, J, D

    def _few(self, t: float, I: list[int], J: list[int], D: list[float]
             ) -> tuple[float, float]:
        """update's work on a few close pairs, pair by pair: the same figures as its
        masks and reductions, which cost a microsecond or so each however few the
        pairs (measured: a step of the 30-agent reference scenario has 1–5)."""
        is_a = self._a
        avoids = self._avoids
        per = self.per_agent_min
        d_m = self.d_m
        d_aa = d_ab = math.inf
        bad_i: list[int] = []
        bad_j: list[int] = []
        bad_d: list[float] = []
        for i, j, d in zip(I, J, D, strict=True):
            if not (avoids[i] or avoids[j]):
                if is_a[i] or is_a[j]:
                    self._uncounted(t, i, j, d)
                continue  # B–B: not counted
            if is_a[i]:
                if is_a[j]:
                    if d < d_aa:
                        d_aa = d
                elif d < d_ab:
                    d_ab = d
            elif d < d_ab:  # is_a[j], or the pair would have been skipped above
                d_ab = d
            if d < per[i]:
                per[i] = d
            if d < per[j]:
                per[j] = d
            if d < d_m:
                bad_i.append(i)
                bad_j.append(j)
                bad_d.append(d)
        if d_aa < self.min_aa:
            self.min_aa = d_aa
        if d_ab < self.min_ab:
            self.min_ab = d_ab
        if bad_d:
            self._mark(t, bad_i, bad_j, bad_d)
        return (d_aa if d_aa != math.inf else math.nan,
                d_ab if d_ab != math.inf else math.nan)

    def _mark(self, t: float, I: list[int], J: list[int], D: list[float]) -> None:
        touch = 2.0 * self.rho
        for i, j, d in zip(I, J, D, strict=True):
            pair = (self.ids[i], self.ids[j])
            self.violation_pairs.setdefault(pair, t)
            if self.first_violation is None:
                self.first_violation = t
            if d < touch:
                self.collision_pairs.setdefault(pair, t)
                if self.first_collision is None:
                    self.first_collision = t

    def _uncounted(self, t: float, i: int, j: int, d: float) -> None:
        if d < self.min_uncounted:
            self.min_uncounted = d
        if d < self.d_m:
            pair = (self.ids[i], self.ids[j])
            self.uncounted_violations.setdefault(pair, t)
            if d < 2.0 * self.rho:
                self.uncounted_collisions.setdefault(pair, t)

    def observe_far(self, poses: np.ndarray) -> None:
        """Exact smallest distances when no pair came within the cutoff (rare, cheap)."""
        if math.isfinite(self.min_aa) and (math.isfinite(self.min_ab) or self._only_a):
            return
        p = poses[:, :2]
        diff = p[:, None, :] - p[None, :, :]
        d = np.sqrt((diff ** 2).sum(-1))
        np.fill_diagonal(d, math.inf)
        if self._stopped:
            av = self._avoids_np
            d = np.where(av[:, None] | av[None, :], d, math.inf)
        a = self.is_a
        if a.sum() > 1:
            self.min_aa = min(self.min_aa, float(d[np.ix_(a, a)].min()))
        if a.any() and (~a).any():
            self.min_ab = min(self.min_ab, float(d[np.ix_(a, ~a)].min()))
        np.minimum(self.per_agent_min, np.where(a[:, None] | a[None, :], d, math.inf).min(1),
                   out=self.per_agent_min)

    def summary(self) -> dict:
        def fin(v: float) -> float | None:
            return None if not math.isfinite(v) else round(v, 6)
        has_b = not self.is_a.all()
        return {
            "min_distance": {
                "AA": fin(self.min_aa) if self.is_a.sum() > 1 else None,
                "AB": fin(self.min_ab) if has_b else None,
                "obstacle": fin(self.min_obstacle) if self.obstacles.size else None,
            },
            "collisions": len(self.collision_pairs),
            "violations": len(self.violation_pairs),
        }

    def uncounted_summary(self) -> dict:
        """The pairs left out of the counts because no body in them avoids
        (module docstring): in summary.json as ``uncounted``."""
        return {
            "min_distance": (round(self.min_uncounted, 6)
                             if math.isfinite(self.min_uncounted) else None),
            "collisions": len(self.uncounted_collisions),
            "violations": len(self.uncounted_violations),
            "collision_pairs": sorted("-".join(p) for p in self.uncounted_collisions),
            "violation_pairs": sorted("-".join(p) for p in self.uncounted_violations),
        }

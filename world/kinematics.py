"""Unicycle kinematics (2), for the whole fleet at once.

Poses are ``(N, 3)`` arrays of ``[x, y, θ]`` (m, m, rad) and controls ``(N, 2)``
arrays of ``[u, ω]`` (m/s, rad/s), one row per agent, everywhere in the world.
"""

from __future__ import annotations

import math

import numpy as np


def check_poses(poses: np.ndarray, n: int | None = None) -> np.ndarray:
    """Return ``poses`` as a float array, checking it is ``(N, 3)`` and finite."""
    a = np.asarray(poses, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = "(N, 3)" if n is None else f"({n}, 3)"
        raise ValueError(f"poses must be {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("poses must be finite")
    return a


def check_controls(controls: np.ndarray, n: int) -> np.ndarray:
    a = np.asarray(controls, dtype=float)
    if a.shape != (n, 2):
        raise ValueError(f"controls must be ({n}, 2), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("controls must be finite")
    return a


def unicycle_step(poses: np.ndarray, controls: np.ndarray, dt: float,
                  out: np.ndarray | None = None) -> np.ndarray:
    """Advance every pose by ``dt`` under constant controls.

    Exact integration of the unicycle for constant (u, ω) over the step (arcs,
    not Euler chords), so that the world's trajectories do not depend on dt
    more than they must; straight-line limit for |ω| dt → 0. The caller checks
    shapes once where values enter; this is the per-step hot path.

    The sines and cosines are ``math``'s (the C library's), one agent at a time, not
    numpy's: numpy computes them with its own AVX-512 code where the CPU has it and
    with the C library's elsewhere, and the two differ in the last bit (numpy issue
    #23523). A crowd amplifies one bit into a different run, so the same scenario and
    seed gave different outcomes on an Intel and an AMD machine (perturbed
    paper-20-classB variant 2 violated d_m on one and not on the other).
    """
    res = out if out is not None else np.empty_like(poses)
    if len(poses) <= _PY_ROWS:
        return _step_rows(poses, controls, dt, res)
    x = poses[:, 0]
    y = poses[:, 1]
    th = poses[:, 2]
    u = controls[:, 0]
    w = controls[:, 1]
    n = len(th)
    dth = w * dt
    th1 = th + dth
    small = np.abs(dth) < 1e-9
    # sinc-style form: Δx = u dt · sin(Δθ/2)/(Δθ/2) · cos(θ + Δθ/2)
    half = 0.5 * dth
    factor = np.where(small, 1.0, _each(math.sin, half, n) / np.where(small, 1.0, half))
    mid = th + half
    step = u * dt * factor
    res[:, 0] = x + step * _each(math.cos, mid, n)
    res[:, 1] = y + step * _each(math.sin, mid, n)
    res[:, 2] = np.fromiter(map(math.atan2, map(math.sin, th1.tolist()),
                                map(math.cos, th1.tolist())), float, n)
    return res


# Up to this many bodies, one Python loop over the rows beats numpy's per-call overhead
# (measured at 30: 40 against 56 µs a step). The two paths are bit for bit the same:
# the same IEEE operations in the same order, and math's sin, cos and atan2 in both.
_PY_ROWS = 64


def _step_rows(poses: np.ndarray, controls: np.ndarray, dt: float,
               res: np.ndarray) -> np.ndarray:
    sin = math.sin
    cos = math.cos
    atan2 = math.atan2
    inf = math.inf
    flat: list[float] = []
    put = flat.extend
    for (x, y, th), (u, w) in zip(poses.tolist(), controls.tolist(), strict=True):
        dth = w * dt
        th1 = th + dth
        if u == 0.0 and x and y and -inf < th1 < inf:
            # standing (parked, most bodies of a converged fleet): with a finite new
            # heading every term is finite, the step is ±0, and x + ±0 is x exactly for
            # x ≠ 0, so only the heading's wrap is computed
            put((x, y, atan2(sin(th1), cos(th1))))
            continue
        half = 0.5 * dth
        mid = th + half
        step = u * dt if -1e-9 < dth < 1e-9 else u * dt * (sin(half) / half)
        put((x + step * cos(mid), y + step * sin(mid), atan2(sin(th1), cos(th1))))
    if res.flags.c_contiguous:
        res.reshape(-1)[:] = flat  # a view: no array built in between
    else:
        res[:] = np.array(flat).reshape(-1, 3)
    return res


def _each(f, a: np.ndarray, n: int) -> np.ndarray:
    """``f`` (one of math's) of each of the ``n`` values of ``a``, as an array."""
    return np.fromiter(map(f, a.tolist()), float, n)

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
    res = out if out is not None else np.empty_like(poses)
    res[:, 0] = x + step * _each(math.cos, mid, n)
    res[:, 1] = y + step * _each(math.sin, mid, n)
    res[:, 2] = np.fromiter(map(math.atan2, map(math.sin, th1.tolist()),
                                map(math.cos, th1.tolist())), float, n)
    return res


def _each(f, a: np.ndarray, n: int) -> np.ndarray:
    """``f`` (one of math's) of each of the ``n`` values of ``a``, as an array."""
    return np.fromiter(map(f, a.tolist()), float, n)

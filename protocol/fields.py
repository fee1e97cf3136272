"""Vector fields of Sections III–IV: the family (1)/(3), the attractive field (8),
the repulsive fields (9)–(12), the obstacle function (13), the bumps (14) and (21),
and the static feedback plan (17).

Two flavours live here. The scalar functions work on plain floats and also
return the time derivative of the field along a given motion, because the
steering law needs φ̇ and plain-Python arithmetic on 2-vectors is several
times faster than numpy at this size. The ``*_np`` functions take ``(M, 2)``
arrays and exist for analysis, plots and the property tests of Theorems 1–3.

Angles in radians, lengths in metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Below this norm a field is treated as vanishing: its direction is undefined.
TINY = 1e-12


# ---------------------------------------------------------------------------
# The family (1)/(3): F(r) = λ (pᵀr) r − p (rᵀr)
# ---------------------------------------------------------------------------
def family(lam: float, px: float, py: float, x: float, y: float) -> tuple[float, float]:
    """F_{λ,p}(r) of (1), unnormalised."""
    pr = px * x + py * y
    rr = x * x + y * y
    return lam * pr * x - px * rr, lam * pr * y - py * rr


def family_dot(lam: float, px: float, py: float, x: float, y: float,
               vx: float, vy: float) -> tuple[float, float]:
    """d/dt F_{λ,p}(r) along ṙ = v: (∂F/∂r) v = λ(pᵀv) r + λ(pᵀr) v − 2 p (rᵀv)."""
    pr = px * x + py * y
    pv = px * vx + py * vy
    rv = x * vx + y * vy
    return (lam * (pv * x + pr * vx) - 2.0 * px * rv,
            lam * (pv * y + pr * vy) - 2.0 * py * rv)


def family_jacobian(lam: float, px: float, py: float, x: float, y: float) -> np.ndarray:
    """∂F/∂r of (1) as a 2×2 array: λ (r pᵀ + (pᵀr) I) − 2 p rᵀ."""
    pr = px * x + py * y
    return np.array([
        [lam * (x * px + pr) - 2 * px * x, lam * x * py - 2 * px * y],
        [lam * y * px - 2 * py * x, lam * (y * py + pr) - 2 * py * y],
    ])


def family_np(lam: float, p: Sequence[float], r: np.ndarray) -> np.ndarray:
    """F_{λ,p} at every row of ``r`` (M, 2) → (M, 2)."""
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or r.shape[1] != 2:
        raise ValueError(f"r must be (M, 2), got {r.shape}")
    p = np.asarray(p, dtype=float).reshape(2)
    pr = r @ p
    rr = np.einsum("ij,ij->i", r, r)
    return lam * pr[:, None] * r - p[None, :] * rr[:, None]


def family_matrix(lam: float, x: float, y: float) -> np.ndarray:
    """A(λ, r) of (4), with F = A(λ, r) p."""
    return np.array([[(lam - 1.0) * x * x - y * y, lam * x * y],
                     [lam * x * y, (lam - 1.0) * y * y - x * x]])


def family_matrix_det(lam: float, x: float, y: float) -> float:
    """det A(λ, r) = −(λ−1)(x²+y²)² (proof of Theorem 1): A is singular off the
    origin only for λ = 1, so F = A p vanishes only at r = 0 when λ ≠ 1."""
    return -(lam - 1.0) * (x * x + y * y) ** 2


def normalise_dot(fx: float, fy: float, fdx: float,
                  fdy: float) -> tuple[float, float, float, float]:
    """Unit field G = F/‖F‖ and its time derivative Ġ = (Ḟ − G (Gᵀ Ḟ)) / ‖F‖.

    Returns zeros where ‖F‖ vanishes (the normalised fields of (8) and (12) are
    defined as 0 on their singular sets).
    """
    n = math.sqrt(fx * fx + fy * fy)
    if n < TINY:
        return 0.0, 0.0, 0.0, 0.0
    gx = fx / n
    gy = fy / n
    proj = gx * fdx + gy * fdy
    return gx, gy, (fdx - gx * proj) / n, (fdy - gy * proj) / n


# ---------------------------------------------------------------------------
# Attractive (8) and repulsive (9)–(12) fields
# ---------------------------------------------------------------------------
def attractive(dx: float, dy: float, pgx: float, pgy: float,
               vx: float = 0.0, vy: float = 0.0) -> tuple[float, float, float, float]:
    """(8): the unit dipole field λ = 2 about the goal, at δ = r − r_g.

    Returns (Gx, Gy, Ġx, Ġy) with Ġ the derivative along ṙ = v; zero at δ = 0.
    """
    fx, fy = family(2.0, pgx, pgy, dx, dy)
    fdx, fdy = family_dot(2.0, pgx, pgy, dx, dy, vx, vy)
    return normalise_dot(fx, fy, fdx, fdy)


def obstacle_axis(ox: float, oy: float, gx: float, gy: float) -> tuple[float, float]:
    """p_i: unit vector from the goal to the obstacle centre.

    The paper writes φ_i = atan2(−y_oi, −x_oi) + π with the goal at the origin,
    which is the bearing of the obstacle seen from the goal.
    """
    a = math.atan2(oy - gy, ox - gx)
    return math.cos(a), math.sin(a)


def repulsive(dx: float, dy: float, px: float, py: float,
              vx: float = 0.0, vy: float = 0.0) -> tuple[float, float, float, float]:
    """(12): unit repulsive field about an obstacle, at δ_i = r − r_oi.

    Far side (pᵀδ ≥ 0, region A_i): λ = 1, tangential to circles about the
    obstacle. Goal side (pᵀδ < 0, region B_i): λ = 0, i.e. the constant −p.
    Returns (Gx, Gy, Ġx, Ġy); zero on the singular half-line of the λ = 1 branch.
    """
    if px * dx + py * dy < 0.0:
        return -px, -py, 0.0, 0.0
    fx, fy = family(1.0, px, py, dx, dy)
    fdx, fdy = family_dot(1.0, px, py, dx, dy, vx, vy)
    return normalise_dot(fx, fy, fdx, fdy)


# ---------------------------------------------------------------------------
# Bumps (14) and (21)
# ---------------------------------------------------------------------------
def cubic_coefficients_obstacle(beta_f: float, beta_z: float) -> tuple[float, float, float, float]:
    """(14): a, b, c, d with σ(β_F) = 1, σ(β_Z) = 0 and zero slope at both ends."""
    D = (beta_z - beta_f) ** 3
    return (2.0 / D, -3.0 * (beta_z + beta_f) / D, 6.0 * beta_z * beta_f / D,
            beta_z * beta_z * (beta_z - 3.0 * beta_f) / D)


def cubic_coefficients_agent(d_r: float, d_c: float) -> tuple[float, float, float, float]:
    """(21): a, b, c, e with σ(d_r) = 1, σ(d_c) = 0 and zero slope at both ends.

    Note the orientation is reversed with respect to (14): σ is 1 near the
    neighbour and 0 far from it.
    """
    D = (d_r - d_c) ** 3
    return (-2.0 / D, 3.0 * (d_r + d_c) / D, -6.0 * d_r * d_c / D,
            d_c * d_c * (3.0 * d_r - d_c) / D)


def bump_obstacle(beta: float, beta_f: float, beta_z: float) -> tuple[float, float]:
    """σ_i of (14) and dσ/dβ. 1 far from the obstacle (β < β_F), 0 in its zone (β > β_Z)."""
    if beta < beta_f:
        return 1.0, 0.0
    if beta > beta_z:
        return 0.0, 0.0
    a, b, c, d = cubic_coefficients_obstacle(beta_f, beta_z)
    return ((a * beta + b) * beta + c) * beta + d, (3.0 * a * beta + 2.0 * b) * beta + c


def bump_agent(dist: float, d_r: float, d_c: float) -> tuple[float, float]:
    """σ_ij of (21) and dσ/dd. 1 closer than d_r, 0 beyond d_c."""
    if dist < d_r:
        return 1.0, 0.0
    if dist > d_c:
        return 0.0, 0.0
    a, b, c, e = cubic_coefficients_agent(d_r, d_c)
    return ((a * dist + b) * dist + c) * dist + e, (3.0 * a * dist + 2.0 * b) * dist + c


class AgentBump:
    """(21) with its coefficients computed once: the hot path calls it per neighbour."""

    __slots__ = ("a", "b", "c", "d_c", "d_r", "e")

    def __init__(self, d_r: float, d_c: float) -> None:
        self.d_r = d_r
        self.d_c = d_c
        self.a, self.b, self.c, self.e = cubic_coefficients_agent(d_r, d_c)


# ---------------------------------------------------------------------------
# Static plan (17) among circular obstacles
# ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ObstacleGeom:
    """A circular obstacle prepared for one agent and one goal."""

    ox: float  # m
    oy: float  # m
    radius: float  # m, ϱ_oi
    px: float  # unit axis from the goal to the centre (x)
    py: float  # (y)
    beta_f: float  # m², β at ϱ_F (outer edge of the blending zone)
    beta_z: float  # m², β at ϱ_Z = ϱ_oi + ϱ + ϱ_ε
    rho_f2: float  # m², ϱ_F², below which the obstacle matters at all
    rho_z: float  # m, ϱ_Z (the speed cap's reach check; no default: 0 would silently skip it)

    @staticmethod
    def make(ox: float, oy: float, radius: float, blend: float, rho: float, rho_eps: float,
             gx: float, gy: float) -> ObstacleGeom:
        rho_z = radius + rho + rho_eps
        rho_f = rho_z + blend
        px, py = obstacle_axis(ox, oy, gx, gy)
        return ObstacleGeom(ox, oy, radius, px, py, radius * radius - rho_f * rho_f,
                            radius * radius - rho_z * rho_z, rho_f * rho_f, rho_z)


def zones_overlap(obstacles: Sequence[tuple[float, float, float]], rho: float,
                  rho_eps: float) -> list[tuple[int, int]]:
    """Pairs (i, j) that break (16): ‖r_oi − r_oj‖ < ϱ_Zi + ϱ_Zj."""
    bad = []
    for i, (xi, yi, ri) in enumerate(obstacles):
        for j in range(i + 1, len(obstacles)):
            xj, yj, rj = obstacles[j]
            if math.hypot(xi - xj, yi - yj) < (ri + rho + rho_eps) + (rj + rho + rho_eps):
                bad.append((i, j))
    return bad


def static_plan(x: float, y: float, gx: float, gy: float, pgx: float, pgy: float,
                obstacles: Sequence[ObstacleGeom], vx: float = 0.0,
                vy: float = 0.0) -> tuple[float, float, float, float]:
    """(17): F* = (Π σ_i) Fg + Σ (1 − σ_i) F_oi, and its derivative along ṙ = v.

    Returns (Fx, Fy, Ḟx, Ḟy), unnormalised (in blending zones ‖F*‖ < 1).
    """
    gfx, gfy, gdx, gdy = attractive(x - gx, y - gy, pgx, pgy, vx, vy)
    if not obstacles:
        return gfx, gfy, gdx, gdy
    # Only obstacles whose blending zone contains r contribute a non-trivial σ.
    active = []
    for ob in obstacles:
        dx = x - ob.ox
        dy = y - ob.oy
        rr = dx * dx + dy * dy
        if rr < ob.rho_f2:
            beta = ob.radius * ob.radius - rr
            s, ds = bump_obstacle(beta, ob.beta_f, ob.beta_z)
            sdot = ds * (-2.0 * (dx * vx + dy * vy))
            active.append((s, sdot, dx, dy, ob))
    if not active:
        return gfx, gfy, gdx, gdy
    prod = 1.0
    for s, *_ in active:
        prod *= s
    fx = prod * gfx
    fy = prod * gfy
    fdx = prod * gdx
    fdy = prod * gdy
    for k, (s, sdot, dx, dy, ob) in enumerate(active):
        # d/dt Π σ = Σ_k σ̇_k Π_{j≠k} σ_j
        others = 1.0
        for j, (sj, *_) in enumerate(active):
            if j != k:
                others *= sj
        fdx += sdot * others * gfx
        fdy += sdot * others * gfy
        ox_, oy_, odx, ody = repulsive(dx, dy, ob.px, ob.py, vx, vy)
        fx += (1.0 - s) * ox_
        fy += (1.0 - s) * oy_
        fdx += -sdot * ox_ + (1.0 - s) * odx
        fdy += -sdot * oy_ + (1.0 - s) * ody
    return fx, fy, fdx, fdy


def heading_rate(fx: float, fy: float, fdx: float, fdy: float) -> float:
    """φ̇ for φ = atan2(F_y, F_x): (F_x Ḟ_y − F_y Ḟ_x) / ‖F‖².

    The paper's printed formula omits the division; F* is not unit length in
    blending zones, so it is kept here.
    """
    n2 = fx * fx + fy * fy
    if n2 < TINY:
        return 0.0
    return (fx * fdy - fy * fdx) / n2


def wrap(a: float) -> float:
    """Wrap an angle to (−π, π]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi

"""Sections III–IV as properties: Theorems 1–3, the bumps, Lemma 1, the
tangential property and the analytic derivatives against finite differences."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import fields as F

coords = st.floats(-5, 5, allow_nan=False)
lams = st.floats(-3, 4, allow_nan=False).filter(lambda v: abs(v - 1.0) > 1e-3)
angles = st.floats(-math.pi, math.pi, allow_nan=False)


def num_jacobian(f, x, y, h=1e-6):
    fx1, fy1 = f(x + h, y)
    fx0, fy0 = f(x - h, y)
    gx1, gy1 = f(x, y + h)
    gx0, gy0 = f(x, y - h)
    return np.array([[(fx1 - fx0) / (2 * h), (gx1 - gx0) / (2 * h)],
                     [(fy1 - fy0) / (2 * h), (gy1 - gy0) / (2 * h)]])


@settings(max_examples=200, deadline=None)
@given(lams, angles, coords, coords)
def test_theorem1_only_singular_point_is_origin(lam, a, x, y):
    """For λ ≠ 1, F = A(λ, r) p vanishes only at r = 0: det A = −(λ−1)‖r‖⁴ (and the
    analytic Jacobian matches a finite difference)."""
    px, py = math.cos(a), math.sin(a)
    r2 = x * x + y * y
    fx, fy = F.family(lam, px, py, x, y)
    if r2 > 1e-4:
        # ‖F‖ ≥ min(|λ−1|, 1)·‖r‖² up to rounding: bounded away from zero off the origin.
        assert math.hypot(fx, fy) >= 0.5 * min(abs(lam - 1.0), 1.0) * r2 - 1e-9
    A = F.family_matrix(lam, x, y)
    np.testing.assert_allclose(A @ [px, py], [fx, fy], atol=1e-9)
    assert np.linalg.det(A) == pytest.approx(F.family_matrix_det(lam, x, y), rel=1e-6,
                                             abs=1e-9)
    J = F.family_jacobian(lam, px, py, x, y)
    Jn = num_jacobian(lambda u, v: F.family(lam, px, py, u, v), x, y)
    np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-5)


def test_theorem1_lambda_one_vanishes_on_the_axis():
    # λ = 1: F = (pᵀr) r − p‖r‖² vanishes on the whole line through p (not isolated).
    for s in (-2.0, 0.5, 3.0):
        assert F.family(1.0, 1.0, 0.0, s, 0.0) == pytest.approx((0.0, 0.0), abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 4, allow_nan=False), angles, coords, coords)
def test_theorem2_mirror_symmetry_about_p(lam, a, x, y):
    """Reflecting r across the axis of p reflects F: the axis is a mirror line."""
    p = np.array([math.cos(a), math.sin(a)])
    M = 2 * np.outer(p, p) - np.eye(2)  # reflection across span(p)
    r = np.array([x, y])
    fr = np.array(F.family(lam, *p, *r))
    fm = np.array(F.family(lam, *p, *(M @ r)))
    np.testing.assert_allclose(fm, M @ fr, atol=1e-9 * max(1.0, r @ r))


@pytest.mark.parametrize("lam", [0.0, 0.5, 2.0, 3.0])
@pytest.mark.parametrize("start", [(1.0, 0.7), (-0.8, 1.3), (0.3, -0.9)])
def test_theorem3_integral_curves(lam, start):
    """Along integral curves of F (p = [1, 0]): (x²+y²)^(λ/2) / y^(λ−1) is constant."""
    def g(r):
        f = np.array(F.family(lam, 1.0, 0.0, *r))
        return f / np.linalg.norm(f)

    def invariant(r):
        x, y = r
        return (x * x + y * y) ** (lam / 2) / abs(y) ** (lam - 1)

    r = np.array(start, dtype=float)
    c0 = invariant(r)
    h = 2e-3
    for _ in range(300):  # RK4 in arc length
        k1 = g(r)
        k2 = g(r + h / 2 * k1)
        k3 = g(r + h / 2 * k2)
        k4 = g(r + h * k3)
        r = r + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if abs(r[1]) < 0.05 or r @ r < 0.01:
            break
        assert invariant(r) == pytest.approx(c0, rel=1e-6)


def test_special_members_of_the_family():
    # λ = 0: parallel to −p; λ = 1: tangent to circles about the origin;
    # λ = 2: tangent to circles through the origin that are tangent to p.
    for x, y in [(1.0, 2.0), (-0.5, 0.3)]:
        fx, fy = F.family(0.0, 1.0, 0.0, x, y)
        assert fy == pytest.approx(0.0) and fx < 0
        fx, fy = F.family(1.0, 1.0, 0.0, x, y)
        assert fx * x + fy * y == pytest.approx(0.0, abs=1e-12)
        fx, fy = F.family(2.0, 1.0, 0.0, x, y)
        # circle through origin tangent to x-axis: centre (0, k) with k = (x²+y²)/(2y)
        k = (x * x + y * y) / (2 * y)
        assert fx * x + fy * (y - k) == pytest.approx(0.0, abs=1e-9)


def test_family_np_matches_scalar():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(50, 2))
    out = F.family_np(2.0, [0.6, 0.8], r)
    for k in range(50):
        np.testing.assert_allclose(out[k], F.family(2.0, 0.6, 0.8, *r[k]))
    with pytest.raises(ValueError, match=r"\(M, 2\)"):
        F.family_np(2.0, [1, 0], np.zeros((3, 3)))


# --- bumps ------------------------------------------------------------------
def test_obstacle_bump_values_and_flat_ends():
    bf, bz = -0.5, -0.1
    assert F.bump_obstacle(bf - 0.1, bf, bz) == (1.0, 0.0)
    assert F.bump_obstacle(bz + 0.1, bf, bz) == (0.0, 0.0)
    assert F.bump_obstacle(bf, bf, bz)[0] == pytest.approx(1.0)
    assert F.bump_obstacle(bz, bf, bz)[0] == pytest.approx(0.0, abs=1e-12)
    assert F.bump_obstacle(bf, bf, bz)[1] == pytest.approx(0.0, abs=1e-9)
    assert F.bump_obstacle(bz, bf, bz)[1] == pytest.approx(0.0, abs=1e-9)
    betas = np.linspace(bf, bz, 101)
    vals = [F.bump_obstacle(b, bf, bz)[0] for b in betas]
    assert all(a >= b for a, b in itertools.pairwise(vals))  # monotone
    for b in betas[1:-1]:
        h = 1e-7
        fd = (F.bump_obstacle(b + h, bf, bz)[0] - F.bump_obstacle(b - h, bf, bz)[0]) / (2 * h)
        assert F.bump_obstacle(b, bf, bz)[1] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_agent_bump_values_and_flat_ends():
    dr, dc = 1.0, 1.2
    assert F.bump_agent(0.9, dr, dc) == (1.0, 0.0)
    assert F.bump_agent(1.3, dr, dc) == (0.0, 0.0)
    assert F.bump_agent(dr, dr, dc)[0] == pytest.approx(1.0)
    assert F.bump_agent(dc, dr, dc)[0] == pytest.approx(0.0, abs=1e-12)
    assert F.bump_agent(dr, dr, dc)[1] == pytest.approx(0.0, abs=1e-9)
    assert F.bump_agent(dc, dr, dc)[1] == pytest.approx(0.0, abs=1e-9)
    assert F.bump_agent(1.1, dr, dc)[0] == pytest.approx(0.5)
    ds = np.linspace(dr, dc, 101)
    vals = [F.bump_agent(d, dr, dc)[0] for d in ds]
    assert all(a >= b for a, b in itertools.pairwise(vals))


# --- repulsive field, Lemma 1, plan derivative ------------------------------
def _geom(ox=0.0, oy=0.0, gx=-3.0, gy=0.5, radius=0.3, blend=0.2, rho=0.2, rho_eps=0.05):
    return F.ObstacleGeom.make(ox, oy, radius, blend, rho, rho_eps, gx, gy)


def test_tangential_property_in_region_A():
    """In A_i (far side of the obstacle from the goal) the field is tangent to circles."""
    ob = _geom()
    rng = np.random.default_rng(1)
    n = 0
    for _ in range(500):
        dx, dy = rng.uniform(-0.8, 0.8, 2)
        if ob.px * dx + ob.py * dy >= 0 and abs(ob.py * dx - ob.px * dy) > 1e-6:
            gx, gy, _, _ = F.repulsive(dx, dy, ob.px, ob.py)
            assert gx * dx + gy * dy == pytest.approx(0.0, abs=1e-12)
            assert math.hypot(gx, gy) == pytest.approx(1.0)
            n += 1
        elif ob.px * dx + ob.py * dy < 0:
            assert F.repulsive(dx, dy, ob.px, ob.py)[:2] == (-ob.px, -ob.py)
    assert n > 100


def test_lemma1_blend_never_vanishes_off_singular_set():
    gx, gy, th = -3.0, 0.5, 0.3
    ob = _geom(gx=gx, gy=gy)
    rho_z = ob.radius + 0.2 + 0.05
    rho_f = math.sqrt(ob.rho_f2)
    rng = np.random.default_rng(2)
    checked = 0
    for _ in range(3000):
        rad = rng.uniform(rho_z, rho_f)
        a = rng.uniform(-math.pi, math.pi)
        x, y = rad * math.cos(a), rad * math.sin(a)
        # skip the singular half-line behind the obstacle (axis p, far side)
        if abs(ob.py * x - ob.px * y) < 1e-3 and ob.px * x + ob.py * y > 0:
            continue
        fx, fy, _, _ = F.static_plan(x, y, gx, gy, math.cos(th), math.sin(th), [ob])
        assert math.hypot(fx, fy) > 1e-6
        checked += 1
    assert checked > 2500


@pytest.mark.parametrize("point", [(0.5, 0.2), (0.0, 0.62), (-0.6, 0.1), (2.0, 1.0)])
def test_static_plan_derivative_matches_finite_difference(point):
    gx, gy, th = -3.0, 0.5, 0.3
    ob = _geom(gx=gx, gy=gy)
    vx, vy = 0.3, -0.4
    x, y = point
    _, _, fdx, fdy = F.static_plan(x, y, gx, gy, math.cos(th), math.sin(th), [ob], vx, vy)
    h = 1e-6
    a = F.static_plan(x + vx * h, y + vy * h, gx, gy, math.cos(th), math.sin(th), [ob])
    b = F.static_plan(x - vx * h, y - vy * h, gx, gy, math.cos(th), math.sin(th), [ob])
    assert fdx == pytest.approx((a[0] - b[0]) / (2 * h), rel=1e-4, abs=1e-6)
    assert fdy == pytest.approx((a[1] - b[1]) / (2 * h), rel=1e-4, abs=1e-6)


def test_attractive_field_points_into_goal_along_p():
    # Behind the goal on its axis the unit field points along p_g.
    g = F.attractive(-2.0, 0.0, 1.0, 0.0)
    assert g[:2] == pytest.approx((1.0, 0.0))
    assert F.attractive(0.0, 0.0, 1.0, 0.0) == (0.0, 0.0, 0.0, 0.0)


def test_zones_overlap_names_pairs():
    obs = [(0.0, 0.0, 0.1), (0.5, 0.0, 0.1), (3.0, 0.0, 0.1)]
    assert F.zones_overlap(obs, rho=0.2, rho_eps=0.0) == [(0, 1)]
    assert F.zones_overlap(obs, rho=0.1, rho_eps=0.0) == []


@pytest.mark.parametrize("a,b", [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi),
                                 (3 * math.pi, math.pi), (7.0, 7.0 - 2 * math.pi)])
def test_wrap(a, b):
    assert F.wrap(a) == pytest.approx(b)

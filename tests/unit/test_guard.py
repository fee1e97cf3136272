"""The guard (Robust.guard_horizon): the last word on the command while a class-B is
within d_c. Its prediction, its choice against a brute-force search over the same
grid, when decide calls it, and what it does to a class-B crowd."""

from __future__ import annotations

import math

import numpy as np
import pytest

import protocol.decision as dec
from protocol.decision import Goal, Memory, Neighbour, _clearance, _guard, decide
from protocol.params import Params, Robust
from protocol.scenario import load_scenario
from tests.support.gen import perturbed_starts
from world.sim import simulate

P = Params()
T = 0.05  # s, the control period
H = Robust().guard_horizon


def _geo(nbrs, x=0.0, y=0.0):
    """decide's per-neighbour tuple (no inflation)."""
    out = []
    for nb in nbrs:
        rx, ry = x - nb.x, y - nb.y
        d = math.hypot(rx, ry)
        out.append((rx, ry, d, d, nb.u * math.cos(nb.theta), nb.u * math.sin(nb.theta),
                    nb.is_b, nb.is_b, nb.ubound if nb.is_b else P.epsilon_i))
    return out


def _b(x, y, theta, u=0.3):
    return Neighbour("b1", x, y, theta, u, 0.0, True, False, False, 0.3)


def _a(name, x, y, theta, u):
    return Neighbour(name, x, y, theta, u, 0.0, False, False, False, P.u_max)


def _predicted(theta, u, omega, nbrs, horizon=H, n=4000):
    """The smallest distance over the horizon, by stepping the motion _guard assumes
    (the chord of the first period's arc, then straight on) finely in time."""
    h1, h2 = theta + 0.5 * omega * T, theta + omega * T
    least = math.inf
    for t in np.linspace(0.0, horizon, n):
        if t <= T:
            px, py = u * t * math.cos(h1), u * t * math.sin(h1)
        else:
            px = u * T * math.cos(h1) + u * (t - T) * math.cos(h2)
            py = u * T * math.sin(h1) + u * (t - T) * math.sin(h2)
        for nb in nbrs:
            qx = nb.x + nb.u * math.cos(nb.theta) * t
            qy = nb.y + nb.u * math.sin(nb.theta) * t
            least = min(least, math.hypot(px - qx, py - qy))
    return least


def _clear(theta, u, omega, nbrs):
    h, g = theta + 0.5 * omega * T, theta + omega * T
    return _clearance(u * math.cos(h), u * math.sin(h), u * math.cos(g), u * math.sin(g),
                      _geo(nbrs), P.d_m, T, H - T, -math.inf)


def _brute(theta, u, omega, nbrs):
    """_guard's docstring, as a plain search over the whole grid."""
    c0 = _clear(theta, u, omega, nbrs)
    if c0 >= dec._GUARD_OK:
        return None
    us = (-P.u_max, -0.5 * P.u_max, 0.0, 0.5 * P.u_max, P.u_max, u)
    ws = (-P.omega_max, -0.5 * P.omega_max, 0.0, 0.5 * P.omega_max, P.omega_max, omega)
    best_key, best = None, None
    for n, uc in enumerate(us):
        for k, wc in enumerate(ws):
            c = min(_clear(theta, uc, wc, nbrs), dec._GUARD_ENOUGH)
            key = (c, -(abs(uc - u) / P.u_max + abs(wc - omega) / P.omega_max), -(6 * n + k))
            if best_key is None or key > best_key:
                best_key, best = key, (uc, wc)
    return best if best_key[0] > c0 else None


def test_the_predicted_clearance_is_the_nearest_approach_of_the_assumed_motion():
    rng = np.random.default_rng(5)
    for _ in range(40):
        nbrs = [_b(*rng.uniform(-1.2, 1.2, 2), rng.uniform(-math.pi, math.pi)),
                _a("a1", *rng.uniform(-1.2, 1.2, 2), rng.uniform(-math.pi, math.pi),
                   rng.uniform(-1, 1))]
        th, u, w = rng.uniform(-math.pi, math.pi), rng.uniform(-1, 1), rng.uniform(-10, 10)
        got = _clear(th, u, w, nbrs)
        want = min(_predicted(th, u, w, nbrs) - P.d_m, dec._GUARD_ENOUGH)
        assert got == pytest.approx(want, abs=2e-4)


def test_a_clear_command_is_left_alone():
    # a class-B 1.15 m ahead driving away: nothing comes near d_m
    nbrs = [_b(1.15, 0.0, 0.0)]
    assert _guard(0.0, 0.5, 0.0, _geo(nbrs), P, 0.0, T, H) is None


def test_a_class_b_head_on_is_backed_away_from():
    # 0.95 m ahead, closing at 0.3 m/s while we drive at it at 0.5 m/s: d_m in 0.19 s
    nbrs = [_b(0.95, 0.0, math.pi)]
    assert _clear(0.0, 0.5, 0.0, nbrs) < 0.0
    u, omega = _guard(0.0, 0.5, 0.0, _geo(nbrs), P, 0.0, T, H)
    assert u < 0.0  # backing off is the only way to keep d_m
    assert _predicted(0.0, u, omega, nbrs) >= P.d_m


def test_among_commands_that_keep_enough_clearance_the_nearest_wins():
    # a class-B beside us closing slowly: many grid commands keep enough clearance
    nbrs = [_b(0.0, 0.9, -math.pi / 2, 0.3)]
    got = _guard(0.0, 0.2, 1.0, _geo(nbrs), P, 0.0, T, H)
    assert got == _brute(0.0, 0.2, 1.0, nbrs)
    assert _clear(0.0, *got, nbrs) >= dec._GUARD_ENOUGH


def _command(rng, top, grid):
    """A command's u or ω: mostly uniform, but often exactly on the guard's grid (a
    saturated command), one ulp off it, ±0 or tiny: the cases its pruning of
    duplicate candidates has to get right."""
    kind = int(rng.integers(0, 6))
    if kind == 0:
        return float(grid[int(rng.integers(0, len(grid)))])
    if kind == 1:
        g = float(grid[int(rng.integers(0, len(grid)))])
        return math.nextafter(g, math.inf if rng.random() < 0.5 else -math.inf)
    if kind == 2:
        return float(rng.choice([0.0, -0.0, 1e-17, -1e-17, 1e-300]))
    return float(rng.uniform(-top, top))


def test_the_guard_matches_a_search_over_the_whole_grid():
    """Its early exits (candidates nearest the command first, a candidate stopped once
    a neighbour holds it to the best so far) and its pruning (candidates that move as
    an earlier one) change nothing, commands on and next to the grid included."""
    rng = np.random.default_rng(11)
    um, om = P.u_max, P.omega_max
    u_grid = (-um, -0.5 * um, 0.0, 0.5 * um, um)
    w_grid = (-om, -0.5 * om, 0.0, 0.5 * om, om)
    fired = 0
    for _ in range(600):
        nbrs = [_b(*(rng.uniform(0.8, 1.2) * np.array([math.cos(a), math.sin(a)])),
                   rng.uniform(-math.pi, math.pi))
                for a in rng.uniform(-math.pi, math.pi, int(rng.integers(1, 3)))]
        for k in range(int(rng.integers(0, 5))):
            a, d = rng.uniform(-math.pi, math.pi), rng.uniform(0.8, 1.25)
            nbrs.append(_a(f"a{k}", d * math.cos(a), d * math.sin(a),
                           rng.uniform(-math.pi, math.pi), rng.uniform(-1, 1)))
        th = rng.uniform(-math.pi, math.pi)
        u, w = _command(rng, um, u_grid), _command(rng, om, w_grid)
        got = _guard(th, u, w, _geo(nbrs), P, 0.0, T, H)
        want = _brute(th, u, w, nbrs)
        assert got == want and (got is None or all(
            math.copysign(1.0, a) == math.copysign(1.0, b) for a, b in zip(got, want,
                                                                           strict=True))), (u, w)
        fired += got is not None
    assert 60 < fired < 540  # both outcomes exercised


def _decide(nbrs, robust=None, theta=0.0):
    goal = Goal.make(5.0, 0.0, 0.0)
    mem = Memory(T)
    d = decide(0.0, 0.0, theta, goal, nbrs, P, robust or Robust(), mem)
    return d, mem


def test_decide_calls_the_guard_only_with_a_class_b_within_d_c():
    # On a line between a class-B closing head-on 0.95 m ahead and a class-A closing
    # from 0.9 m behind: the speed law's compromise lets both near, the guard less so.
    nbrs = [_b(0.95, 0.0, math.pi), _a("a1", -0.9, 0.0, 0.0, 0.3)]
    off, m_off = _decide(nbrs, Robust(guard_horizon=0.0))
    on, m_on = _decide(nbrs)
    assert m_off.n_guard == 0 and m_on.n_guard == 1
    assert _predicted(0.0, on.u, on.omega, nbrs) > _predicted(0.0, off.u, off.omega, nbrs) + 0.01
    # the same bodies, both class-A: the protocol's, untouched
    a = [_a("a2", 0.95, 0.0, math.pi, 0.3), _a("a1", -0.9, 0.0, 0.0, 0.3)]
    d1, m1 = _decide(a)
    d2, _m2 = _decide(a, Robust(guard_horizon=0.0))
    assert m1.n_guard == 0 and d1 == d2
    # a class-B beyond d_c: not yet
    _d, m = _decide([_b(1.22, 0.0, math.pi)])
    assert m.n_guard == 0


def _crowd(seed, *overrides):
    return simulate(perturbed_starts(load_scenario("paper-20-classB", list(overrides)),
                                     seed)).summary


@pytest.mark.slow
@pytest.mark.parametrize("seed", [106, 121])
def test_the_guard_clears_crowd_variants_that_collided_without_it(seed):
    """Perturbed paper-20-classB, ideal channel: without the guard a class-B hits a
    class-A in variant 106, and two class-A collide in variant 121, each pressed by
    its own class-B (measured on 288 variants: 11 violating without the guard, none
    with it; docs/reliability.md §2, the guard). The variants were chosen on runs
    that are the same on every CPU (world/kinematics.py): variant 2, chosen before,
    violated on one machine only. Measured with the opening-rate escape of then
    (escape_horizon = 0): the planned escape alone clears variant 106 too."""
    without = _crowd(seed, "robust.guard_horizon=0", "robust.escape_horizon=0")
    assert without["violations"] > 0 and without["rules"]["guard"] == 0
    s = _crowd(seed, "robust.escape_horizon=0")
    assert s["violations"] == 0 and s["collisions"] == 0 and s["converged"] == 16
    assert s["rules"]["guard"] > 0
    s = _crowd(seed)  # and with both (the defaults)
    assert s["violations"] == 0 and s["collisions"] == 0 and s["converged"] == 16
    assert s["rules"]["guard"] > 0


def test_a_neighbour_that_reversed_is_predicted_at_the_mean_of_its_two_velocities():
    """Robust.guard_reversals, the antiphase of fresh variant 336: a class-A 0.98 m
    ahead, facing us, advanced at 1 m/s last period and backs away at 1 m/s now."""
    toward = _a("a1", 0.98, 0.0, math.pi, 1.0)  # velocity (−1, 0)
    away = _a("a1", 0.98, 0.0, math.pi, -1.0)  # velocity (+1, 0)
    b = _b(-1.1, 0.0, 0.0)  # behind us, closing
    mem = Memory(T)
    geo1 = _geo([toward, b])
    assert dec._unreversed([toward, b], geo1, mem) is geo1  # nothing known yet
    geo2 = _geo([away, b])
    raw = list(geo2)
    seen = dec._unreversed([away, b], geo2, mem)
    assert geo2 == raw  # decide's own tuples are left alone
    assert seen[0][4:6] == pytest.approx((0.0, 0.0), abs=1e-12)
    assert seen[0][:4] == geo2[0][:4] and seen[0][6:] == geo2[0][6:]
    assert seen[1] == geo2[1]  # a class-B's sensed motion, as it is
    # Driving at it: against its last velocity that looks safe; against the mean
    # (standing still) it would bring it to 0.58 m.
    assert _guard(0.0, 1.0, 0.0, geo2, P, 0.0, T, H) is None
    g = _guard(0.0, 1.0, 0.0, seen, P, 0.0, T, H)
    assert g is not None and g[0] < 1.0
    # a neighbour that goes on as it went is predicted as it is
    geo3 = _geo([away, b])
    assert dec._unreversed([away, b], geo3, mem) is geo3
    assert set(mem.vel) == {"a1"}
    assert mem.vel["a1"][4:6] == (pytest.approx(1.0), pytest.approx(0.0, abs=1e-12))


def test_decide_forgets_the_velocities_once_no_class_b_is_near():
    nbrs = [_b(0.95, 0.0, math.pi), _a("a1", -0.9, 0.0, 0.0, 0.3)]
    goal = Goal.make(5.0, 0.0, 0.0)
    mem = Memory(T)
    decide(0.0, 0.0, 0.0, goal, nbrs, P, Robust(), mem)
    assert set(mem.vel) == {"a1"}
    decide(0.0, 0.0, 0.0, goal, [_a("a1", -0.9, 0.0, 0.0, 0.3)], P, Robust(), mem)
    assert mem.vel == {}
    decide(0.0, 0.0, 0.0, goal, nbrs, P, Robust(), mem)
    decide(0.0, 0.0, 0.0, goal, [], P, Robust(), mem)
    assert mem.vel == {}
    off = Memory(T)
    decide(0.0, 0.0, 0.0, goal, nbrs, P, Robust(guard_reversals=False), off)
    assert off.vel == {}


@pytest.mark.slow
def test_two_guarded_agents_facing_each_other_no_longer_fall_into_antiphase():
    """Fresh variant 336 (perturbed paper-20-classB, ideal channel): a17 and a12, each
    pressed by its own class-B, reversed and advanced in turn until b02 and b03 hit
    them. Predicting a neighbour that reversed at the mean of its last two velocities
    clears it (measured on 1248 variants: docs/reliability.md §2, the guard)."""
    without = _crowd(336, "robust.guard_reversals=false")
    assert without["violations"] > 0 and without["rules"]["guard"] > 0
    s = _crowd(336)
    assert s["violations"] == 0 and s["collisions"] == 0 and s["converged"] == 16

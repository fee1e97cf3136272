"""The per-agent decision function: each speed-law case (23a–d) on a worked
example, the steering law, φ̇ against a finite difference, the stale-information
rules and the arrival latch."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.decision import (
    CASES,
    Goal,
    Heard,
    Memory,
    Neighbour,
    Sensed,
    _round_dead,
    _turn_first,
    brake,
    build_neighbours,
    decide,
    field_and_rate,
)
from protocol.fields import ObstacleGeom, wrap
from protocol.params import Params, Robust

P = Params()
R = Robust(inflate=False)
FAR = Goal.make(10.0, 0.0, 0.0)  # u_c = 0.5 tanh(10) ≈ 0.5
UC = 0.5 * math.tanh(10.0)


def nb_a(x, y, theta, u, b=False, nc=False, age=0.0, nid="k"):
    return Neighbour(nid, x, y, theta, u, age, False, b, nc, P.u_max, P.u_max * age)


def nb_b(x, y, theta, u=0.3, ubound=0.3, nid="o"):
    return Neighbour(nid, x, y, theta, u, 0.0, True, False, False, ubound)


def run(nbrs, x=0.0, y=0.0, theta=0.0, goal=FAR, params=P, robust=R, memory=None):
    return decide(x, y, theta, goal, nbrs, params, robust, memory or Memory())


def test_protocol_package_does_not_import_zenoh():
    # In a fresh interpreter: other tests in this process may have imported zenoh.
    code = ("import sys, protocol.decision, protocol.fields, protocol.scenario, protocol.wire, "
            "protocol.classify; print('zenoh' in sys.modules, 'asyncio' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_free_agent_drives_at_nominal_speed():
    d = run([])
    assert CASES[d.case] == "free"
    assert d.u == pytest.approx(UC)
    assert (d.b, d.mu, d.nc) == (False, False, False)


def test_23a_head_on_class_a_neighbour():
    # k ahead at 0.9 m coming towards i at 0.5 m/s: J = -0.9, u_is|k = 0.5·0.45/(-0.9)
    d = run([nb_a(0.9, 0.0, math.pi, 0.5)])
    w = (0.9 - 0.8) / (0.95 - 0.8)
    expected = UC * w + 0.5 * (0.5 * 0.9 / -0.9) * (1 - w)
    assert CASES[d.case] == "a"
    assert d.u == pytest.approx(expected)
    assert (d.b, d.mu, d.nc) == (False, False, False)


def test_23a_neighbour_moving_away_allows_more():
    d = run([nb_a(0.9, 0.0, 0.0, 0.5)])
    w = (0.9 - 0.8) / (0.95 - 0.8)
    assert d.u == pytest.approx(min(UC, UC * w + 0.5 * 0.5 * (1 - w)))


def test_23a_never_reverses_at_d_m():
    d = run([nb_a(0.8, 0.0, math.pi, 0.5)])
    assert CASES[d.case] == "a"
    assert d.u == 0.0


def test_23a_ignores_neighbour_behind_that_cooperates():
    # i moves away from k (J > 0) and k is slower: no constraint binds.
    d = run([nb_a(-0.9, 0.0, 0.0, 0.1)])
    assert d.u == pytest.approx(UC)


def test_23b_class_b_ahead_makes_i_back_off():
    d = run([nb_b(0.9, 0.0, math.pi)])
    w = (0.9 - 0.8) / (1.2 - 0.8)
    u_s = 0.3 * 1.2 / -0.9
    assert CASES[d.case] == "b"
    assert d.u == pytest.approx(UC * w + u_s * (1 - w))
    assert d.u < 0
    assert (d.b, d.mu, d.nc) == (True, False, True)


def test_23b_class_b_behind_makes_i_flee_forward():
    d = run([nb_b(-0.82, 0.0, 0.0)], memory=None)
    w = (0.82 - 0.8) / (1.2 - 0.8)
    u_s = 0.3 * 1.2 / 0.82
    assert d.u == pytest.approx(max(UC, UC * w + u_s * (1 - w)))
    # at the boundary the radial escape rate u·cos exceeds the class-B bound u_o
    assert d.u >= 0.3


def test_23c_neighbour_busy_with_class_b_gets_full_responsibility():
    # k reports b = 1 and is in case (b) (nc): i takes the whole safe speed, may reverse
    d = run([nb_a(0.9, 0.0, math.pi, 0.5, b=True, nc=True)])
    w = (0.9 - 0.8) / (0.95 - 0.8)
    assert CASES[d.case] == "c"
    assert d.mu is True
    assert d.u == pytest.approx(UC * w + (0.5 * 0.9 / -0.9) * (1 - w))
    d = run([nb_a(0.8, 0.0, math.pi, 0.5, b=True, nc=True)])
    assert d.u == pytest.approx(-0.5)  # reversing is allowed in (23c)


def test_23c_lower_bound_from_non_cooperating_neighbour_behind():
    # k behind, backing into i (its b = 1, nc): i must move away at least as fast
    d = run([nb_a(-0.8, 0.0, math.pi, -0.6, b=True, nc=True)])
    assert d.u == pytest.approx(0.6)


def test_23d_both_sets():
    o = nb_b(1.1, 0.0, math.pi)  # class-B ahead: upper bound (25)
    k = nb_a(-0.9, 0.0, 0.0, 0.1, b=True, nc=False)  # class-A behind, busy with a class-B
    d = run([k, o])
    w_o = (1.1 - 0.8) / (1.2 - 0.8)
    upper = UC * w_o + (0.3 * 1.2 / -1.1) * (1 - w_o)
    assert CASES[d.case] == "d"
    assert (d.b, d.mu) == (True, True)
    assert d.u == pytest.approx(upper)


def _weight(d, j_over_d=1.0):
    return j_over_d / (max(d - 0.8, 0.0) + 0.05)


def test_squeeze_between_class_b_and_class_a_takes_the_max_min_speed():
    k = nb_a(0.9, 0.0, math.pi, 0.5, b=True, nc=False)  # ahead: upper bound
    o = nb_b(-1.1, 0.0, 0.0)  # class-B behind: lower bound, larger than the upper one
    d = run([k, o], robust=Robust(guard_horizon=0.0))  # the law's (the guard: test_guard.py)
    w_k = (0.9 - 0.8) / (0.95 - 0.8)
    upper = UC * w_k + 0.5 * (0.5 * 0.9 / -0.9) * (1 - w_k)
    w_o = (1.1 - 0.8) / (1.2 - 0.8)
    lower = UC * w_o + (0.3 * 1.2 / 1.1) * (1 - w_o)
    assert lower > upper
    wu, wl = _weight(0.9), _weight(1.1)
    assert d.u == pytest.approx((wu * upper + wl * lower) / (wu + wl))
    assert d.nc is True  # the class-A neighbour's bound is not met: it is told


def test_squeezed_agent_balances_weighted_shortfalls_and_says_so():
    front = nb_a(0.85, 0.0, math.pi, 0.5, b=True, nc=True, nid="f")
    back = nb_a(-0.82, 0.0, 0.0, 0.5, b=True, nc=True, nid="r")
    d = run([front, back])
    w_f = (0.85 - 0.8) / (0.95 - 0.8)
    upper = UC * w_f + (0.5 * 0.85 / -0.85) * (1 - w_f)
    w_r = (0.82 - 0.8) / (0.95 - 0.8)
    lower = -1.0 * w_r + (0.5 * 0.82 / 0.82) * (1 - w_r)
    wu, wl = _weight(0.85), _weight(0.82)
    assert d.u == pytest.approx((wu * upper + wl * lower) / (wu + wl))
    assert upper < d.u < lower  # nearer (behind) weighs more: u leans to its bound
    assert d.nc is True


def test_inflation_by_age_shrinks_distance():
    fresh = run([nb_a(1.0, 0.0, math.pi, 0.5)], robust=Robust())
    old = run([nb_a(1.0, 0.0, math.pi, 0.5, age=0.15)], robust=Robust())
    assert CASES[fresh.case] == "conflict" and fresh.u == pytest.approx(UC)
    # 1.0 − 1.0·0.15 = 0.85 is inside the safe-speed band
    assert CASES[old.case] == "a" and old.u < fresh.u
    assert old.d_min == pytest.approx(0.85)


def test_u_eps_is_held_through_the_conflict():
    m = Memory()
    goal = Goal.make(3.0, 0.0, 0.0)
    run([nb_a(1.0, 0.6, 0.0, 0.5)], x=0.0, goal=goal, memory=m)
    held = m.u_eps
    assert held == pytest.approx(0.5 * math.tanh(3.0))
    d = run([nb_a(2.5, 0.6, 0.0, 0.5)], x=1.5, goal=goal, memory=m)
    assert m.u_eps == held and d.u == pytest.approx(held)
    run([], x=1.6, goal=goal, memory=m)
    assert m.u_eps is None and not m.in_conflict


def test_u_eps_of_an_agent_pushed_off_its_goal_is_not_held_below_u_c():
    # Parked at its goal, pushed 5 cm off (past the latch's 2 goal_radius) with a
    # neighbour 1.1 m away (within d_c, beyond d_ε: the conflict, and no bound from it):
    # u_iε is captured there, 0.5 tanh(0.05). Pushed on to 0.8 m it is not held at
    # that: its nominal speed is u_c (bench.scan tight 9633 crawled at 0.025 m/s).
    goal = Goal.make(0.0, 0.0, 0.0)
    m = Memory()
    m.arrived = True
    run([nb_a(1.15, 0.0, 0.0, 0.0)], x=0.05, theta=math.pi, goal=goal, memory=m)
    assert m.returning and m.in_conflict
    held = m.u_eps
    assert held == pytest.approx(0.5 * math.tanh(0.05))
    d = run([nb_a(1.9, 0.0, 0.0, 0.0)], x=0.8, theta=math.pi, goal=goal, memory=m)
    assert m.in_conflict and m.u_eps == held  # still the value it entered with
    assert d.u == pytest.approx(0.5 * math.tanh(0.8))
    # with a class-B in view the held value stands (among circling class-B, returning
    # faster ran an agent into a pincer: bench.scan crowd-many-b 9676)
    m3 = Memory()
    m3.arrived = True
    run([nb_a(1.15, 0.0, 0.0, 0.0)], x=0.05, theta=math.pi, goal=goal, memory=m3)
    d3 = run([nb_a(1.9, 0.0, 0.0, 0.0), nb_b(0.8, -1.22, 0.0, u=0.0)], x=0.8, theta=math.pi,
             goal=goal, memory=m3)
    assert m3.returning and d3.u == pytest.approx(held)
    # a silent class-A (a lossy link, a dead robot) is no class-B for this
    m4 = Memory()
    m4.arrived = True
    run([nb_a(1.15, 0.0, 0.0, 0.0)], x=0.05, theta=math.pi, goal=goal, memory=m4)
    silent = Neighbour("s", 0.8, -1.22, 0.0, 0.0, 0.0, True, False, False, P.u_max, 0.0,
                       silent=True)
    d4 = run([nb_a(1.9, 0.0, 0.0, 0.0), silent], x=0.8, theta=math.pi, goal=goal, memory=m4)
    assert d4.u == pytest.approx(0.5 * math.tanh(0.8))
    # never home, the same conflict holds its u_iε (test_u_eps_is_held_through_the_conflict)
    m2 = Memory()
    run([nb_a(1.15, 0.0, 0.0, 0.0)], x=0.05, theta=math.pi, goal=goal, memory=m2)
    d2 = run([nb_a(1.9, 0.0, 0.0, 0.0)], x=0.8, theta=math.pi, goal=goal, memory=m2)
    assert not m2.returning and d2.u == pytest.approx(m2.u_eps) and m2.u_eps < 0.05


def test_hysteresis_keeps_neighbour_in_band():
    p = Params(hysteresis=0.05)
    m = Memory()
    run([nb_a(0.9, 0.0, math.pi, 0.5)], params=p, memory=m)
    assert "k" in m.band
    d = run([nb_a(0.97, 0.0, math.pi, 0.5)], params=p, memory=m)  # beyond d_ε, within h
    assert "k" in m.band and CASES[d.case] == "a"
    d = run([nb_a(0.97, 0.0, math.pi, 0.5)], params=P, memory=Memory())
    assert CASES[d.case] == "conflict"


def test_steering_law_26_and_saturation():
    # heading off the field by 0.5 rad with no neighbours: ω = −k_ω(θ − φ) + φ̇
    goal = FAR
    d = run([], theta=0.5, goal=goal)
    _, _, phi, phi_dot = field_and_rate(0.0, 0.0, d.u * math.cos(0.5), d.u * math.sin(0.5),
                                          goal, [], P)
    assert d.omega == pytest.approx(-2.5 * (0.5 - phi) + phi_dot)
    m = Memory()
    d = run([], theta=3.0, goal=goal, params=Params(omega_max=0.5), memory=m)
    assert d.omega == pytest.approx(-0.5) and m.n_sat_omega == 1


@pytest.mark.parametrize("theta", [0.5, 1.0, 2.0, 3.0, -1.0])
def test_a_turn_at_omega_max_slows_by_the_cosine_of_the_heading_error(theta):
    # Alone, the field along +x at the origin (φ = 0): with ω_max = 10 the paper's u,
    # with ω_max = 0.5 (26) saturates and u is u_c cos⁺(θ − φ), but not below
    # ω_max ϱ/8 = 0.025 m/s: nearly standing once the field is behind, turning towards
    # it at ω_max either way.
    fast = run([], theta=theta)
    assert fast.phi == 0.0 and fast.u == pytest.approx(UC) and abs(fast.omega) < 10.0
    m = Memory()
    slow = run([], theta=theta, params=Params(omega_max=0.5), memory=m)
    assert m.n_sat_omega == 1
    assert slow.u == pytest.approx(max(UC * math.cos(theta), 0.5 * P.rho / 8), abs=1e-12)
    assert slow.omega == pytest.approx(-0.5 if theta > 0 else 0.5)


def test_a_turn_at_the_default_omega_max_keeps_the_papers_speed():
    # (26) asks for 15 rad/s and gets 10, with the field behind: at 10 rad/s the
    # nominal speed (≤ k_u = 0.5 m/s) turns on a circle of 5 cm at most, left alone
    m = Memory()
    d = run([], theta=3.0, params=Params(k_omega=5.0), memory=m)
    assert m.n_sat_omega == 1 and d.omega == -10.0 and d.u == pytest.approx(UC)


def test_a_turn_at_omega_max_slows_with_class_a_neighbours_but_not_with_a_class_b_in_view():
    # The field behind (θ = 2 rad, φ = 0), a body 1.22 m off beside and behind, beyond
    # d_c: a class-A neighbour leaves the rule on, a class-B in view turns it off
    # (docs/protocol.md §13).
    p = Params(omega_max=0.5)
    with_a = run([nb_a(-1.2, 0.2, math.pi, 0.3)], theta=2.0, params=p)
    with_b = run([nb_b(-1.2, 0.2, math.pi)], theta=2.0, params=p)
    assert CASES[with_a.case] == CASES[with_b.case] == "free"
    assert with_a.u == pytest.approx(0.5 * P.rho / 8) and with_a.omega == -0.5
    assert with_b.u == pytest.approx(UC) and with_b.omega == -0.5


def test_turn_first_keeps_the_speed_laws_lower_bound_and_scales_the_feed_forward():
    # (θ, φ, φ̇, u, ω, floor, wide, k_ω, ω_max): a lower bound above u cos e wins, and so
    # does the floor of wide turns; u is never raised; φ̇ scales with the speed
    assert _turn_first(1.2, 0.0, 0.0, 0.5, -2.0, 0.3, 0.0, 2.5, 2.0) == (0.3, -2.0)
    assert _turn_first(1.2, 0.0, 0.0, 0.5, -2.0, 0.0, 0.3, 2.5, 2.0) == (0.3, -2.0)
    assert _turn_first(1.2, 0.0, 0.0, 0.5, -2.0, 0.6, 0.0, 2.5, 2.0) == (0.5, -2.0)
    assert _turn_first(1.2, 0.0, 0.0, 0.5, -2.0, 0.0, 0.6, 2.5, 2.0) == (0.5, -2.0)
    # (26) asks −2.5 + 10 = 7.5 rad/s of 5.5; at the speed cut by cos 1, φ̇ is cut alike
    # and ω = −2.5 + 10 cos 1 ≈ 2.9 is within the limit
    u, w = _turn_first(1.0, 0.0, 10.0, 0.5, 5.5, 0.0, 0.0, 2.5, 5.5)
    assert u == pytest.approx(0.5 * math.cos(1.0))
    assert w == pytest.approx(-2.5 + 10.0 * math.cos(1.0)) and w < 5.5
    assert _turn_first(2.0, 0.0, 1.0, 0.5, -2.0, 0.0, 0.0, 2.5, 2.0) == (0.0, -2.0)


def test_heading_gain_is_k_omega_b_while_a_class_b_is_within_d_c():
    # A class-B 1.1 m away on the left, crossing: same u, same field, only the gain
    # on the heading error differs.
    near = [nb_b(0.3, 1.06, -1.2, u=0.3)]
    fast = run(near, theta=-1.0, params=Params(k_omega_b=4.0))
    paper = run(near, theta=-1.0, params=Params(k_omega_b=0.0))
    assert fast.u == paper.u and fast.phi == paper.phi
    assert abs(fast.omega) < P.omega_max and abs(paper.omega) < P.omega_max
    assert fast.omega - paper.omega == pytest.approx(-(4.0 - 2.5) * wrap(-1.0 - fast.phi))
    assert fast.omega != paper.omega
    # beyond d_c (still sensed) and with class-A neighbours only: the paper's gain
    far = [nb_b(0.3, 1.2, -1.2, u=0.3)]
    assert run(far, theta=-1.0, params=Params(k_omega_b=4.0)).omega == \
        run(far, theta=-1.0, params=Params(k_omega_b=0.0)).omega
    mates = [nb_a(0.3, 1.0, -1.2, 0.3, nc=True)]
    assert run(mates, theta=-1.0, params=Params(k_omega_b=4.0)).omega == \
        run(mates, theta=-1.0, params=Params(k_omega_b=0.0)).omega
    # never below the paper's gain
    slow = run(near, theta=-1.0, params=Params(k_omega_b=1.0))
    assert slow.omega == paper.omega


@pytest.mark.parametrize(("obstacles", "swirl"), [(False, 0.0), (True, 0.0), (False, 0.5),
                                                  (True, -0.4)])
def test_phi_dot_matches_finite_difference(obstacles, swirl):
    goal = Goal.make(4.0, 1.0, 0.3)
    obs = (ObstacleGeom.make(1.6, 0.9, 0.3, 0.5, 0.4, 0.0, goal.x, goal.y),) if obstacles else ()
    nbrs = [nb_a(0.9, 0.6, 2.0, 0.4, nid="n1"), nb_a(-0.3, -1.05, 0.5, 0.3, nid="n2"),
            nb_b(0.2, 1.1, -1.5, u=0.25)]
    x, y, vx, vy = 0.5, 0.2, 0.35, 0.1
    *_, phi_dot = field_and_rate(x, y, vx, vy, goal, nbrs, P, obs, swirl=swirl)
    h = 1e-6

    def phi_at(s):
        moved = [n._replace(x=n.x + s * n.u * math.cos(n.theta),
                            y=n.y + s * n.u * math.sin(n.theta)) for n in nbrs]
        return field_and_rate(x + s * vx, y + s * vy, vx, vy, goal, moved, P, obs,
                              swirl=swirl)[2]

    fd = (phi_at(h) - phi_at(-h)) / (2 * h)
    assert phi_dot == pytest.approx(fd, rel=1e-4, abs=1e-6)


@pytest.mark.parametrize("obstacles", [False, True])
def test_within_d_r_of_a_neighbour_the_field_does_not_depend_on_the_goal(obstacles):
    # (19): the goal term is weighed by the product of (1 - sigma_j), which is 0 when
    # some neighbour is within d_r; field_and_rate then skips computing it at all.
    nbrs = [nb_a(0.5 + 0.9, 0.2, 2.0, 0.4, nid="n1"), nb_b(0.2, 1.3, -1.5, u=0.25)]
    out = set()
    for gx, gy, gth in ((4.0, 1.0, 0.3), (-3.0, 2.0, 2.5), (0.6, -0.5, -1.0)):
        goal = Goal.make(gx, gy, gth)
        obs = ((ObstacleGeom.make(1.6, -0.9, 0.3, 0.5, 0.4, 0.0, gx, gy),) if obstacles
               else ())
        out.add(field_and_rate(0.5, 0.2, 0.35, 0.1, goal, nbrs, P, obs))
    assert len(out) == 1
    fx, fy, phi, _ = out.pop()
    assert math.hypot(fx, fy) > 0.5 and phi == pytest.approx(math.atan2(fy, fx))
    # outside d_r of everyone the goal term is back: the goals give different fields
    far = [nb_a(0.5 + 1.1, 0.2, 2.0, 0.4, nid="n1")]
    assert len({field_and_rate(0.5, 0.2, 0.35, 0.1, Goal.make(gx, gy, 0.0), far, P)
                for gx, gy in ((4.0, 1.0), (-3.0, 2.0))}) == 2


def test_swirl_turns_class_a_nodes_so_a_pair_circles_its_midpoint():
    # Two agents inside each other's d_r (the goal term is off): with the paper's
    # radial node (20) each field points straight away from the other; with swirl
    # both turn counter-clockwise by the angle, so the pair circles its midpoint.
    a = 0.5
    goal = Goal.make(5.0, 0.0, 0.0)
    j = nb_a(0.9, 0.0, math.pi, 0.0, nid="j")  # j at +x, i at the origin
    i = nb_a(0.0, 0.0, 0.0, 0.0, nid="i")
    fi = field_and_rate(0.0, 0.0, 0.0, 0.0, goal, [j], P, swirl=a)
    fj = field_and_rate(0.9, 0.0, 0.0, 0.0, goal, [i], P, swirl=a)
    assert fi[2] == pytest.approx(wrap(math.pi + a))
    assert fj[2] == pytest.approx(a)
    assert field_and_rate(0.0, 0.0, 0.0, 0.0, goal, [j], P)[2] == pytest.approx(math.pi)
    # i moves along fi, j along fj: the same sense of rotation about the midpoint
    for (rx, ry), phi in (((-0.45, 0.0), fi[2]), ((0.45, 0.0), fj[2])):
        assert rx * math.sin(phi) - ry * math.cos(phi) > 0  # r × v > 0: counter-clockwise
    # a class-B's node stays radial: it will not circle with us
    b = nb_b(0.9, 0.0, math.pi, u=0.0)
    assert field_and_rate(0.0, 0.0, 0.0, 0.0, goal, [b], P, swirl=a) == \
        field_and_rate(0.0, 0.0, 0.0, 0.0, goal, [b], P)


def _jam(nbrs, params, calls, memory=None, x=0.0):
    """decide() held still in a conflict for ``calls`` periods of 0.05 s; the last φ."""
    m = memory or Memory(0.05)
    d = None
    for _ in range(calls):
        d = run(nbrs, x=x, theta=0.0, params=params, memory=m)
    return d, m


def test_decide_swirls_only_once_jammed_and_never_near_a_class_b():
    # An agent whose goal is straight ahead, a class-A neighbour in its way, going
    # nowhere (held at the same pose): after jam_time in the conflict its field
    # turns by the swirl, not before.
    p = Params(swirl=0.5, jam_time=1.0)
    ahead = [nb_a(0.95, 0.05, math.pi, 0.0, nid="j")]
    before, m = _jam(ahead, p, 19)  # 0.95 s
    assert m.jam == pytest.approx(0.95)
    paper = run(ahead, theta=0.0, params=Params(swirl=0.0), memory=Memory(0.05))
    assert before.phi == paper.phi
    after, m = _jam(ahead, p, 2, memory=m)
    assert m.jam >= 1.0
    sw = field_and_rate(0.0, 0.0, after.u, 0.0, FAR, ahead, p, swirl=0.5)
    assert after.phi == sw[2] != paper.phi
    # progress (0.1 m nearer the goal) resets the clock
    moved = run(ahead, x=0.11, theta=0.0, params=p, memory=m)
    assert m.jam == 0.0 and moved.phi == run(ahead, x=0.11, params=Params(swirl=0.0)).phi
    # with a class-B sensed, never
    with_b = [*ahead, nb_b(-0.3, 1.2, 0.0, u=0.0)]
    d, m = _jam(with_b, p, 40)
    assert m.jam >= 1.0
    assert d.phi == run(with_b, params=Params(swirl=0.0), memory=_jam(with_b, Params(swirl=0.0),
                                                                       39)[1]).phi
    # but a class-A that fell silent (a dead robot, or messages not getting through on
    # a bad channel) is no reason not to: it is radial like a class-B, the rest swirl
    mute = [*ahead, nb_b(-0.3, 1.2, 0.0, u=0.0)._replace(silent=True)]
    d, m = _jam(mute, p, 40)
    assert d.phi != _jam(mute, Params(swirl=0.0), 40)[0].phi
    # nor when a neighbour says it has one (µ): it may be about to come our way
    told = [nb_a(0.95, 0.05, math.pi, 0.0, b=True, nid="j")]
    d, m = _jam(told, p, 40)
    assert m.jam >= 1.0
    assert d.phi == _jam(told, Params(swirl=0.0), 40)[0].phi
    # ... unless it says its b comes from silent class-A alone (b_silent): on a lossy
    # channel nearly every agent in a crowd says b for such bodies, and nothing swirled
    hush = [nb_a(0.95, 0.05, math.pi, 0.0, b=True, nid="j")._replace(b_silent=True)]
    d, m = _jam(hush, p, 40)
    assert m.jam >= 1.0
    assert d.phi == _jam(ahead, p, 40)[0].phi != _jam(hush, Params(swirl=0.0), 40)[0].phi
    # (it still sets µ, for the speed law: case (23c) rather than (23a))
    assert d.mu and d.case == _jam(told, p, 40)[0].case
    # jam_time is in seconds: a 0.1 s period gets there in half the calls
    _, m = _jam(ahead, p, 10, memory=Memory(0.1))
    assert m.jam == pytest.approx(1.0)


def test_b_silent_says_whether_b_comes_from_silent_class_a_alone():
    mute = nb_b(-0.3, 1.2, 0.0, u=0.0, nid="m")._replace(silent=True)
    real = nb_b(1.0, -1.0, 0.0, nid="o")
    a = nb_a(0.0, -1.1, 0.0, 0.2, nid="k")
    for nbrs, b, b_silent in (([], False, False), ([a], False, False),
                              ([a, mute], True, True), ([mute, real], True, False),
                              ([real], True, False),
                              # a neighbour's b_silent is its own, not ours
                              ([a._replace(b=True, b_silent=True)], False, False)):
        d = run(nbrs)
        assert (d.b, d.b_silent) == (b, b_silent), nbrs
    assert brake(0.0).b_silent is False


def test_memory_period_must_be_positive():
    for bad in (0.0, -0.05, math.nan, math.inf):
        with pytest.raises(ValueError, match="period"):
            Memory(bad)


def test_arrival_latch_parks_the_agent():
    goal = Goal.make(0.0, 0.0, 0.0)
    m = Memory()
    d = run([], x=0.01, y=0.0, goal=goal, memory=m)
    assert m.arrived and d.u == 0.0 and d.omega == 0.0
    d = run([], x=0.05, y=0.0, goal=goal, memory=m)  # pushed off: drives again
    assert not m.arrived and d.u > 0


# --- build_neighbours: stale information -------------------------------------
def sensed(nid, x, y, is_b=False, t=10.0, speed=0.4):
    return Sensed(nid, x, y, 0.0, speed, is_b, t)


def test_fresh_class_a_neighbour_uses_its_message_flags_and_its_sensed_speed():
    heard = {"k": Heard(9.95, 1.0, 0.0, 0.0, 0.33, True, False)}
    rb = Robust()
    (n,) = build_neighbours(10.0, 0.0, 0.0, P, rb, heard, [sensed("k", 1.0, 0.0)])
    # flags from the message; pose and speed sensed now (the message's 0.33 m/s
    # is what it meant to do 50 ms ago, the sensed 0.4 m/s what it does)
    assert not n.is_b and n.u == 0.4 and n.b and n.age == pytest.approx(0.05)
    # the pose is sensed now: only a share of u_max × age inflates the distance
    assert n.infl == pytest.approx(rb.comm_inflation * P.u_max * 0.05)
    assert not n.nc  # fresh enough to count on its cooperation
    heard = {"k": Heard(9.6, 1.0, 0.0, 0.0, 0.33, False, False)}
    (n,) = build_neighbours(10.0, 0.0, 0.0, P, rb, heard, [sensed("k", 1.0, 0.0)])
    assert n.nc  # older than trust_age: we take full responsibility


# A standing body on a channel that delays: hedged for one control period. On a
# channel that is on time, an old message means the ones after it were lost: in full.
NOW = 10.0


@pytest.mark.parametrize(("speed", "said", "age", "late", "memory", "hedged"), [
    (0.0, 0.0, 0.25, True, True, 0.05),  # 0.2 s of delay: one period
    (0.0099, 0.0099, 0.25, True, True, 0.05),  # standing: under 1 cm/s
    (-0.0099, -0.0099, 0.25, True, True, 0.05),  # (reversing counts the same)
    (0.0, 0.0, 0.299, True, True, 0.05),  # just within trust_age (0.3 s)
    (0.0, 0.0, 0.03, True, True, 0.03),  # younger than a period: its age as it is
    (0.0101, 0.0, 0.25, True, True, 0.25),  # moving: what it meant to do counts in full
    (-0.0101, 0.0, 0.25, True, True, 0.25),
    (0.0, 0.0101, 0.25, True, True, 0.25),  # seen standing, but it said it would move
    (0.0, -0.5, 0.25, True, True, 0.25),  # (between reversals, say)
    (0.0, 0.0, 0.25, False, True, 0.25),  # on time, then the next ones lost (to range)
    (0.0, 0.0, 0.31, True, True, 0.31),  # past trust_age
    (0.0, 0.0, 0.25, True, False, 0.25),  # no memory: the control period is not known
])
def test_a_standing_neighbour_on_a_late_channel_is_hedged_for_one_period(
        speed, said, age, late, memory, hedged):
    rb = Robust()
    mem = Memory(0.05, "i") if memory else None
    h = Heard(NOW - age, 1.0, 0.0, 0.0, said, False, False, late=late)
    (n,) = build_neighbours(NOW, 0.0, 0.0, P, rb, {"k": h},
                            [sensed("k", 1.0, 0.0, speed=speed)], memory=mem)
    assert n.infl == pytest.approx(rb.comm_inflation * P.u_max * hedged)
    assert n.age == pytest.approx(age)  # the age itself, and so trust_age, are untouched
    assert n.nc is (age > rb.trust_age)


@pytest.mark.parametrize("delay", [0.0, 0.12])
def test_the_simulator_marks_a_delayed_message_late(monkeypatch, delay):
    import world.sim as sim
    from protocol.scenario import load_scenario

    seen: list[Heard] = []

    def spy(now, x, y, params, robust, heard, *args, **kw):
        seen.extend(heard.values())
        return build_neighbours(now, x, y, params, robust, heard, *args, **kw)

    monkeypatch.setattr(sim, "build_neighbours", spy)
    sim.simulate(load_scenario("paper-20", ["sim.duration=5", f"channel.delay={delay}"]))
    assert seen
    assert all(h.late is bool(delay) for h in seen)


def test_class_a_near_a_class_b_is_assumed_busy_with_it():
    heard = {"k": Heard(9.95, 1.0, 0.0, 0.0, 0.33, False, False)}
    out = build_neighbours(10.0, 0.0, 0.0, P, Robust(), heard,
                           [sensed("k", 1.0, 0.0), sensed("o", 0.5, 0.9, is_b=True)])
    k = next(n for n in out if n.id == "k")
    assert k.nc and not k.b  # its b flag has not reached us, but its class-B is in view
    out = build_neighbours(10.0, 0.0, 0.0, P, Robust(infer_nc=False), heard,
                           [sensed("k", 1.0, 0.0), sensed("o", 0.5, 0.9, is_b=True)])
    assert not next(n for n in out if n.id == "k").nc


def test_only_a_neighbours_own_nc_makes_it_busy():
    # Its message said nc: busy. An old message or a class-B near it makes us take
    # share 1 (nc), but says nothing of where it will steer: not busy.
    now = 10.0
    said = {"k": Heard(9.95, 1.0, 0.0, 0.0, 0.33, False, True)}
    (k,) = build_neighbours(now, 0.0, 0.0, P, Robust(), said, [sensed("k", 1.0, 0.0)])
    assert k.nc and k.busy
    old = {"k": Heard(now - 0.4, 1.0, 0.0, 0.0, 0.33, False, False)}  # past trust_age
    (k,) = build_neighbours(now, 0.0, 0.0, P, Robust(), old, [sensed("k", 1.0, 0.0)])
    assert k.nc and not k.busy
    quiet = {"k": Heard(9.95, 1.0, 0.0, 0.0, 0.33, False, False)}
    out = build_neighbours(now, 0.0, 0.0, P, Robust(), quiet,
                           [sensed("k", 1.0, 0.0), sensed("o", 0.5, 0.9, is_b=True)])
    k = next(n for n in out if n.id == "k")
    assert k.nc and not k.busy
    # field mode: the message is all there is
    (k,) = build_neighbours(now, 0.0, 0.0, P, Robust(), said)
    assert k.nc and k.busy


def test_busy_neighbours_node_weighs_like_a_class_b():
    # The same body at the same place, moving the same way: as a busy class-A its
    # repelling node (20) enters (19) with k_b, exactly as a class-B's does.
    p = Params(k_b=2.0)
    goal = Goal.make(5.0, 1.0, 0.0)
    kw = dict(x=1.05, y=0.3, theta=2.5, u=0.3, age=0.0, b=False, ubound=0.3)
    plain = Neighbour("k", is_b=False, nc=True, **kw)
    busy = plain._replace(busy=True)
    as_b = Neighbour("k", is_b=True, nc=False, **kw)
    f_plain = field_and_rate(0.0, 0.0, 0.4, 0.0, goal, [plain], p)
    f_busy = field_and_rate(0.0, 0.0, 0.4, 0.0, goal, [busy], p)
    assert f_busy == field_and_rate(0.0, 0.0, 0.4, 0.0, goal, [as_b], p)
    assert f_busy != f_plain
    # the node is heavier: F* turns further away from the neighbour
    away = math.atan2(-0.3, -1.05)
    assert abs(wrap(f_busy[2] - away)) < abs(wrap(f_plain[2] - away))
    assert field_and_rate(0.0, 0.0, 0.4, 0.0, goal, [busy], Params(k_b=1.0)) == f_plain


def test_silent_sensed_class_a_becomes_class_b_after_timeout():
    rb = Robust(stale_timeout=0.5, silent_margin=0.2)
    heard = {"k": Heard(9.0, 1.0, 0.0, 0.0, 0.33, False, False)}  # 1 s old
    m = Memory()
    (n,) = build_neighbours(10.0, 0.0, 0.0, P, rb, heard, [sensed("k", 1.0, 0.0)], memory=m)
    # just came into view: not failed yet, its sensed speed stands in, and it is not
    # counted on to cooperate before it is heard
    assert not n.is_b and n.u == 0.4 and n.nc
    (n,) = build_neighbours(10.6, 0.0, 0.0, P, rb, heard, [sensed("k", 1.0, 0.0, t=10.6)],
                            memory=m)
    assert n.is_b and n.ubound == pytest.approx(0.4 + 0.2)  # seen speed + margin
    (n,) = build_neighbours(10.6, 0.0, 0.0, P, Robust(stale_timeout=0.5), heard,
                            [sensed("k", 1.0, 0.0, t=10.6)], memory=m)
    assert n.ubound == 0.4  # the default margin is 0: the sensed speed alone
    assert n.silent  # and known to be a silent class-A, not a true class-B
    (o,) = build_neighbours(10.6, 0.0, 0.0, P, rb, {}, [sensed("o", 1.0, 0.0, is_b=True)])
    assert o.is_b and not o.silent


def test_class_b_uses_its_known_speed_bound_and_range_limit():
    out = build_neighbours(10.0, 0.0, 0.0, P, Robust(), {},
                           [sensed("o", 1.0, 0.0, is_b=True), sensed("far", 2.0, 0.0, True)],
                           b_speed={"o": 0.25})
    assert [n.id for n in out] == ["o"] and out[0].ubound == 0.25


def test_every_kind_of_neighbour_has_every_field():
    """build_neighbours builds its tuples without NamedTuple's __new__ (it is on the
    hot path), so no default fills a field it forgot: every branch gives all of them."""
    now = 10.0
    rb = Robust(stale_timeout=0.5)
    heard = {"a": Heard(9.95, 1.0, 0.0, 0.0, 0.3, True, True, True, True),  # fresh, jammed
             "s": Heard(8.0, 0.0, 1.0, 0.0, 0.3, False, False)}  # silent
    m = Memory()
    m.seen = {"s": 5.0}
    out = build_neighbours(now, 0.0, 0.0, P, rb, heard,
                           [sensed("a", 1.0, 0.0), sensed("s", 0.0, 1.0), sensed("new", -1.0, 0.0),
                            sensed("o", 0.0, -1.0, is_b=True)], memory=m)
    by = {n.id: n for n in out}
    assert all(len(n) == len(Neighbour._fields) for n in out) and len(by) == 4
    assert (by["a"].is_b, by["a"].b, by["a"].busy, by["a"].silent, by["a"].jam,
            by["a"].b_silent) == (False, True, True, False, True, True)
    assert (by["s"].is_b, by["s"].silent, by["s"].busy, by["s"].jam, by["s"].b_silent) == (
        True, True, False, False, False)
    assert (by["new"].is_b, by["new"].nc, by["new"].busy, by["new"].silent,
            by["new"].jam, by["new"].b_silent) == (False, True, False, False, False, False)
    assert (by["o"].is_b, by["o"].silent, by["o"].busy, by["o"].jam, by["o"].b_silent) == (
        True, False, False, False, False)
    (f,) = build_neighbours(now, 0.0, 0.0, P, rb, {"a": heard["a"]}, None)
    assert len(f) == len(Neighbour._fields) and (f.busy, f.silent, f.jam, f.b_silent) == (
        True, False, True, True)


def test_field_mode_predicts_forward():
    heard = {"k": Heard(9.8, 1.0, 0.0, 0.0, 0.5, False, False),
             "old": Heard(5.0, 0.5, 0.0, 0.0, 0.5, False, False)}
    (n,) = build_neighbours(10.0, 0.0, 0.0, P, Robust(), heard, None)
    assert n.id == "k" and n.x == pytest.approx(1.1) and n.age == pytest.approx(0.2)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.floats(-1.2, 1.2), st.just(0),
                          st.floats(0.05, 20.0)), min_size=1, max_size=16))
def test_max_min_is_the_best_compromise(bounds):
    """_max_min's answer is as good as the best of a fine grid and of every
    upper/lower crossing."""
    from protocol.decision import _max_min

    def worst(u):
        return min(w * ((v - u) if up else (u - v)) for up, v, _lev, w in bounds)

    u = _max_min(bounds, -1.0, 1.0)
    assert -1.0 <= u <= 1.0
    cands = [-1.0 + 2.0 * k / 2000 for k in range(2001)]
    cands += [(wa * va + wb * vb) / (wa + wb) for ua, va, _a, wa in bounds if ua
              for ub, vb, _b, wb in bounds if not ub]
    best = max(worst(c) for c in cands if -1.0 <= c <= 1.0)
    assert worst(u) >= best - 1e-9 * max(1.0, abs(best))


def test_a_lone_agent_orbiting_near_its_goal_among_obstacles_homes_after_jam_time():
    # obstacle field 27: a goal 3 cm outside an obstacle's touch circle, and the lone
    # agent orbiting it 0.3-0.5 m off, beyond homing's reach (_home_radius = 0.3 m)
    from tests.support.gen import PARAMS

    p = Params(**PARAMS)
    goal = Goal.make(3.802, 4.603, 0.9)
    obs = (ObstacleGeom.make(3.461, 3.789, 0.448, 0.3, p.rho, p.rho_eps, goal.x, goal.y),)
    x, y, th = 3.45, 4.80, 0.0
    plan = field_and_rate(x, y, 0.0, 0.0, goal, (), p, obs)[2]
    alone = field_and_rate(x, y, 0.0, 0.0, goal, (), p, ())[2]
    assert abs(wrap(plan - alone)) > 0.3  # the plan (17) and the goal term disagree here
    mem = Memory(period=0.05)
    n_jam = round(p.jam_time / 0.05)
    phis = [decide(x, y, th, goal, [], p, Robust(), mem, obs).phi for _ in range(n_jam + 5)]
    # not yet: the plan (slid along the obstacle); then, no nearer in jam_time, the goal
    # term alone (slid too): a different heading, nearer the goal term's
    k = next(k for k, phi in enumerate(phis) if phi != phis[0])
    assert n_jam <= k <= n_jam + 2  # the clock sums periods: 5 s is 100 or 101 of them
    assert len(set(phis[k:])) == 1
    assert abs(wrap(phis[-1] - phis[0])) > 0.2
    assert abs(wrap(phis[-1] - alone)) < abs(wrap(phis[0] - alone))
    assert abs(wrap(phis[0] - plan)) < abs(wrap(phis[0] - alone))
    assert mem.orbit >= p.jam_time
    # coming nearer does not end it; leaving the reach (2.5 ϱ = 1 m) does
    decide(x + 0.1, y - 0.1, th, goal, [], p, Robust(), mem, obs)
    assert mem.orbit >= p.jam_time
    decide(goal.x - 1.2, goal.y, th, goal, [], p, Robust(), mem, obs)
    assert mem.orbit == 0.0 and mem.orbit_best == math.inf
    assert decide(x, y, th, goal, [], p, Robust(), mem, obs).phi == phis[0]


def test_a_goal_that_a_standing_silent_body_covers_is_waited_at_not_circled():
    """A goal nearer than d_m to a dead (silent, standing) robot cannot be reached without
    breaking d_m: the agent waits where it is, heading held, not jammed, not arrived."""
    goal = Goal.make(1.8, 0.0, 0.0)
    dead = nb_b(2.3, 0.3, 1.0, u=0.0, ubound=0.0, nid="d")._replace(silent=True)  # 0.58 m off
    m = Memory()
    for _ in range(200):  # 10 s: long past jam_time
        d = run([dead], x=1.2, theta=0.3, goal=goal, memory=m)  # 1.14 m from it
        assert (d.u, d.omega, d.phi) == (0.0, 0.0, 0.3)
    assert m.n_blocked == 200 and not m.arrived and not m.jammed and not d.jam
    # a body not covering the goal, moving, or not silent (a standing class-B, a
    # class-A still talking) blocks nothing: the agent drives on
    free = Memory()
    assert run([dead._replace(x=2.7, y=0.4)], x=1.2, theta=0.3, goal=goal, memory=free).u > 0.0
    assert run([dead._replace(u=0.2, ubound=0.2)], x=1.2, theta=0.3, goal=goal).u > 0.0
    assert run([dead._replace(silent=False)], x=1.2, theta=0.3, goal=goal).u > 0.0
    assert run([nb_a(2.3, 0.3, 1.0, 0.0, nid="d")], x=1.2, theta=0.3, goal=goal).u > 0.0
    assert free.n_blocked == 0
    # the body moves off (or talks again): the goal is ours again, at once
    assert run([dead._replace(silent=False)], x=1.2, theta=0.3, goal=goal, memory=m).u > 0.0
    # the margin counts: what the speed law keeps us from is d_m + margin
    near = dead._replace(x=1.8 + 0.85, y=0.0)
    assert run([near], goal=goal, x=1.5).u > 0.0
    assert run([near], goal=goal, x=1.5, robust=Robust(inflate=False, margin=0.1)).u == 0.0


def test_a_blocked_goal_gives_way_to_a_class_b_and_to_a_jammed_neighbour():
    """Waiting at a blocked goal is parking, not a reason to stand in everyone's way:
    with class-B closing in the speed follows the escape (a hold there cut a pincer's
    clearance from 0.98 to 0.55 m without the guard, review of 2026-12-23), and a
    jammed class-A neighbour is made way for as a parked agent would."""
    goal = Goal.make(1.8, 0.0, 0.0)
    dead = nb_b(2.3, 0.3, 1.0, u=0.0, ubound=0.0, nid="d")._replace(silent=True)
    b1 = nb_b(0.3, -0.7, math.atan2(0.7, 0.9), u=0.3, nid="b1")
    b2 = nb_b(0.4, 0.8, math.atan2(-0.8, 0.8), u=0.3, nid="b2")
    m = Memory()
    for _ in range(3):
        d = run([dead, b1, b2], x=1.2, theta=0.3, goal=goal, memory=m)
    # the planned escape turns first (u = 0, ω towards its way out), then drives
    assert m.n_blocked == 0 and m.escape and d.phi != 0.3 and d.omega != 0.0
    d = run([dead, b1, b2], x=1.2, theta=d.phi, goal=goal, memory=m)
    assert m.n_blocked == 0 and m.escape and d.u != 0.0
    jammed = Neighbour("j", 0.2, 0.1, 0.0, 0.0, 0.0, False, False, False, P.u_max, jam=True)
    m = Memory()
    d = run([dead, jammed], x=1.2, theta=0.3, goal=goal, memory=m)
    assert m.n_yield == 1 and m.n_blocked == 0 and d.u > 0.0


def test_homing_past_a_dead_robot_latches_once_jammed_and_ends_at_the_goal_or_out_of_view():
    goal = Goal.make(1.8, 0.0, 0.0)
    dead = nb_b(0.9, 0.0, 1.0, u=0.0, ubound=0.0, nid="d")._replace(silent=True)  # 0.9 m off

    def jammed() -> Memory:
        m = Memory()
        m.in_conflict, m.u_eps, m.best, m.jam = True, 0.3, 0.0, P.jam_time
        return m

    m = jammed()
    run([dead], x=1.5, y=0.9, theta=0.0, goal=goal, memory=m)  # 0.95 m from the goal
    assert m.home_dead and m.n_blocked == 0
    # homing steers by the goal term alone: the dead body does not count as on the goal
    home = run([], x=1.5, y=0.9, theta=0.0, goal=goal)
    assert run([dead], x=1.5, y=0.9, theta=0.0, goal=goal, memory=m).phi == pytest.approx(
        home.phi)
    # with the body in the straight way to the goal: round it, along its tangent
    behind = jammed()
    run([dead], x=0.0, y=0.3, theta=0.0, goal=goal, memory=behind)  # 0.95 m from it
    d = run([dead], x=0.0, y=0.3, theta=0.0, goal=goal, memory=behind)
    r = math.hypot(0.9, 0.3)  # the tangent (0.3, 0.9) / r, turned out to 0.25 m beyond d_m
    k = 2.0 * (r - P.d_m - 0.25)
    assert behind.home_dead and d.phi == pytest.approx(
        math.atan2(0.9 / r - k * 0.3 / r, 0.3 / r + k * 0.9 / r))
    assert _round_dead(0.9, 0.0, 1.8, 0.0, 0.9, 0.0, P.d_m + 0.25) is None  # on top: no way
    # a goal on the body's d_m ring (0.82 m off): round it even where the straight way
    # is clear (the goal term's curves dip inside d_m), 0.25 m beyond the goal's radius
    # while 0.5 m or more from the goal, then closing in on that radius, and with less
    # of the tangent within 0.5 rad of the goal's bearing
    ring = dead._replace(x=1.8 - 0.82, y=0.0)
    on = jammed()
    run([ring], x=0.98, y=-0.9, theta=0.0, goal=goal, memory=on)
    d = run([ring], x=0.98, y=-0.9, theta=0.0, goal=goal, memory=on)  # 1.22 m from the goal
    assert on.home_dead and d.phi == pytest.approx(math.atan2(-2.0 * (1.07 - 0.9), 1.0))
    a = -0.3
    x, y = 0.98 + 0.9 * math.cos(a), 0.9 * math.sin(a)
    d = run([ring], x=x, y=y, theta=0.0, goal=goal, memory=on)
    hold = 0.82 + 0.25 * math.hypot(1.8 - x, y) / 0.5
    w = 0.3 / 0.5  # 0.3 rad round from the goal's bearing: that share of the tangent
    tx, ty = -w * math.sin(a), w * math.cos(a)  # the tangent towards the goal
    k = 2.0 * (0.9 - hold)
    assert d.phi == pytest.approx(math.atan2(ty - k * math.sin(a), tx - k * math.cos(a)))
    # lined up with the goal, beyond it: straight in, no side to choose
    d = run([ring], x=1.8 + 0.2, y=0.0, theta=0.0, goal=goal, memory=on)
    assert d.phi == pytest.approx(math.pi)
    run([dead], x=0.9, y=1.3, theta=0.0, goal=goal, memory=m)  # 1.3 m off: still in view
    assert m.home_dead
    run([], x=0.9, y=1.5, theta=0.0, goal=goal, memory=m)  # out of view
    assert not m.home_dead
    m = jammed()
    run([dead], x=1.5, y=0.9, theta=0.0, goal=goal, memory=m)
    run([dead._replace(silent=False)], x=1.5, y=0.9, theta=0.0, goal=goal, memory=m)  # it talks
    assert not m.home_dead
    m = jammed()
    run([dead], x=1.5, y=0.9, theta=0.0, goal=goal, memory=m)
    run([dead], x=1.8, y=0.01, theta=0.0, goal=goal, memory=m)  # at the goal: arrived
    assert m.arrived and not m.home_dead
    # not jammed yet: no homing
    fresh = Memory()
    run([dead], x=1.5, y=0.9, theta=0.0, goal=goal, memory=fresh)
    assert not fresh.home_dead

"""Class-B pincers: class-A agents caught where several class-B paths cross.

Class-B agents yield to no one. When two or three close in from different
sides, every heading the field (19) offers closes on one of them, the speed
bounds (25) contradict each other and the paper's law stalls the agent where
their paths meet. decide() then steers out along a way it plans over
Robust.escape_horizon (_escape_plan; _escape_heading, the heading that opens the
distance to every closing threat fastest, without a plan). Agents passing through
two- and three-class-B pincers get out, and so do agents parked where their paths
meet, at 0.2 and 0.3 m/s.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

import protocol.decision as dec
from protocol.decision import Goal, Memory, Neighbour, decide
from protocol.fields import wrap
from protocol.params import Params, Robust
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


@pytest.mark.parametrize(("n_b", "speed", "parked"), [
    (2, 0.2, False), (2, 0.3, False), (3, 0.2, False), (3, 0.3, False), (2, 0.2, True),
    (2, 0.3, True), (3, 0.2, True), (3, 0.3, True)])
def test_a_pincer_of_class_b(n_b, speed, parked):
    sc = parse_scenario(tomllib.loads(_pincer_toml(n_b, speed, parked)), "pincer")
    s = simulate(sc).summary
    assert s["collisions"] == 0 and s["violations"] == 0, s["min_distance"]
    assert s["min_distance"]["AB"] > sc.params.d_m


def test_squeeze_by_closing_class_b_turns_the_agent_out_of_it():
    """Two class-B closing head-on from both sides along the agent's heading: the
    bounds contradict (one says forwards, one backwards) and the agent, which
    the paper's law would stop, turns to a side."""
    p, rb, mem = Params(), Robust(), Memory()
    goal = Goal.make(5.0, 0.0, 0.0)
    nbrs = [Neighbour("b0", 0.95, 0.0, math.pi, 0.3, 0.0, True, False, False, 0.3),
            Neighbour("b1", -0.95, 0.0, 0.0, 0.3, 0.0, True, False, False, 0.3)]
    d = decide(0.0, 0.0, 0.0, goal, nbrs, p, rb, mem)
    assert mem.escape and mem.n_escape == 1
    assert abs(math.cos(d.phi)) < 0.1  # sideways, perpendicular to both threats
    assert abs(d.omega) > 1.0
    # Once they are past (no class-B within d_c), the field takes over again.
    far = [n._replace(y=3.0) for n in nbrs]
    decide(0.0, 0.0, math.pi / 2, goal, far, p, rb, mem)
    assert not mem.escape


def test_escaping_backwards_the_speed_is_backwards_too():
    """Escaping two class-B that close in from ahead-left and ahead-right, the way out
    is behind: the agent keeps facing them and backs off, at the plan's u_max. Its
    bounds allow up to 0.25 m/s forwards, and the nominal speed is forwards, which
    drove an agent into one of them while it turned (perturbed paper-20-classB
    variant 24)."""
    p, rb, mem = Params(), Robust(), Memory()
    mem.escape = True  # squeezed by them the period before
    goal = Goal.make(10.0, 0.0, 0.0)
    nbrs = [Neighbour("b0", 0.5, 1.0, math.atan2(-1.0, -0.5), 0.3, 0.0, True, False, False,
                      0.3),
            Neighbour("b1", 0.5, -1.0, math.atan2(1.0, -0.5), 0.3, 0.0, True, False, False,
                      0.3)]
    d = decide(0.0, 0.0, 0.0, goal, nbrs, p, rb, mem)
    assert mem.escape and mem.n_escape == 1 and mem.n_dropped == 0  # bounds met
    assert math.cos(d.phi) > 0.99  # still facing them: the escape is straight behind
    assert d.u == -p.u_max
    # the opening-rate escape (escape_horizon = 0) backs off at the nominal speed
    mem = Memory()
    mem.escape = True
    d = decide(0.0, 0.0, 0.0, goal, nbrs, p, Robust(escape_horizon=0.0), mem)
    assert math.cos(d.phi) > 0.99
    assert d.u == pytest.approx(-0.5 * math.tanh(10.0))


def test_a_standing_class_b_is_left_to_the_field():
    """A dead robot (silent, standing) cannot close a pincer: no escape mode, so
    the agent goes round it as the field says instead of backing off for ever."""
    p, rb, mem = Params(), Robust(), Memory()
    goal = Goal.make(5.0, 0.0, 0.0)
    nbrs = [Neighbour("w1", 0.95, 0.0, 0.0, 0.0, 1.0, True, False, False, 0.2),
            Neighbour("b1", -0.95, 0.0, 0.0, 0.0, 1.0, True, False, False, 0.2)]
    decide(0.0, 0.0, 0.0, goal, nbrs, p, rb, mem)
    assert not mem.escape and mem.n_escape == 0


def test_an_agent_that_overshoots_its_goal_re_approaches_straight():
    """0.8 m past the goal, nearly on its axis: the dipole (8) would loop back
    through a circle of diameter |δ|²/|δ⊥| (here 6.4 m and growing); instead
    the agent aims straight at the goal and arrives (measured: crossing at
    0.3 s / 50 % loss, seed 2, drove 40 m away before this rule)."""
    p = Params()
    mem = Memory()
    x, y, _far = _drive_alone(0.1, 12.8, math.pi / 2, Goal.make(0.0, 12.0, math.pi / 2), mem)
    assert mem.arrived and math.hypot(x, y - 12.0) <= p.goal_radius + 1e-9


def _drive_alone(x, y, th, goal, mem, steps=600, dt=0.05):
    """Drive one agent with no neighbours until it arrives; return where it ended
    and the farthest it got from the goal."""
    p, rb = Params(), Robust()
    far = 0.0
    for _ in range(steps):
        d = decide(x, y, th, goal, (), p, rb, mem)
        x += d.u * math.cos(th) * dt
        y += d.u * math.sin(th) * dt
        th += d.omega * dt
        far = max(far, math.hypot(x - goal.x, y - goal.y))
        if mem.arrived:
            break
    return x, y, far


def test_an_agent_that_goes_past_its_re_approach_re_aims_and_arrives():
    """Re-approaching straight, an agent pushed aside on the way in can pass beside
    its goal. Beyond the re-approach's own goal line the dipole points straight
    away along its axis: measured in a dense crossing (30 agents, 0.2 s / 30 %),
    an agent 12 cm past its goal drove 22 m off. It re-aims from where it is."""
    mem = Memory()
    mem.aim = Goal.make(0.0, 0.0, 0.0)  # the re-approach it took: eastwards
    # and it has just gone by, heading on east
    x, y, far = _drive_alone(0.12, 0.01, 0.0, Goal.make(0.0, 0.0, math.pi / 2), mem)
    assert mem.arrived and far < 0.5, (x, y, far)


def _plan_brute(geo, theta, p, horizon, g=(0.0, 0.0), n=2000):
    """_escape_plan's docstring by stepping each candidate finely in time (``g``: the
    unit vector to the goal)."""
    out = []
    for k in range(36):
        a = 2 * math.pi * k / 36
        e = abs(wrap(a - theta))
        turn = min(e, math.pi - e) / p.omega_max
        fwd = 0.0 if math.cos(a) * g[0] + math.sin(a) * g[1] < 0.0 else 1.0
        for sp in (p.u_max, 0.5 * p.u_max):
            least = dec._PLAN_ENOUGH
            for rx, ry, _d, _de, kvx, kvy, _h, is_b, _s in geo:
                t_end = horizon if is_b else dec._PLAN_A_HORIZON
                t = np.linspace(0.0, t_end, n)
                go = np.clip(t - turn, 0.0, None) * sp
                dx = rx + go * math.cos(a) - kvx * t
                dy = ry + go * math.sin(a) - kvy * t
                least = min(least, float(np.hypot(dx, dy).min()) - p.d_m)
            out.append(((least, sp, fwd, -turn), (a, sp)))
    return out


def test_the_escape_plan_is_the_best_of_its_grid():
    """Each candidate's clearance is the exact nearest approach of a turn in place then
    a straight run (checked against fine time steps), and the plan is the best key."""
    rng = np.random.default_rng(3)
    p = Params()
    enough = 0
    for j in range(40):
        geo = []
        loose = j % 2  # every other one with room to spare: the tie-breaks then count
        for k in range(2 if loose else int(rng.integers(2, 4)) + int(rng.integers(0, 3))):
            is_b = k < 2 or rng.random() < 0.3
            a = rng.uniform(-math.pi, math.pi)
            d = rng.uniform(1.1, 1.25) if loose else rng.uniform(0.85, 1.25)
            rx, ry = -d * math.cos(a), -d * math.sin(a)  # r_i − r_k
            th = rng.uniform(-math.pi, math.pi)
            sp = (rng.uniform(0.05, 0.15) if loose else rng.uniform(0.05, 0.4)) if is_b \
                else rng.uniform(-1.0, 1.0)
            geo.append((rx, ry, d, d, sp * math.cos(th), sp * math.sin(th), is_b, is_b, 0.3))
        theta = rng.uniform(-math.pi, math.pi)
        ga = rng.uniform(-math.pi, math.pi)
        g = (math.cos(ga), math.sin(ga))
        got = dec._escape_plan(geo, theta, p.u_max, p.omega_max, p.d_m, 5.0, None, *g)
        brute = _plan_brute(geo, theta, p, 5.0, g)
        top = max(key[0] for key, _c in brute)
        mine = next(key for key, c in brute if c == got)
        # fine steps can only miss a nearest approach, by far less than this
        assert mine[0] >= top - 1e-4
        if top >= dec._PLAN_ENOUGH:  # enough clearance: the fastest, then towards the goal
            ok = [key for key, _c in brute if key[0] >= dec._PLAN_ENOUGH]
            assert mine[1] == max(key[1] for key in ok)
            assert mine[2] == max(key[2] for key in ok if key[1] == mine[1])
            enough += 1
    assert enough >= 10, enough


def test_among_clear_ways_out_the_plan_does_not_turn_its_back_on_the_goal():
    """bench.scan circle-b 9824 in miniature: two class-B side by side 1.5 m behind an
    agent, on parallel lines at 0.37 m/s, its goal behind them. Straight back ahead of
    them (no turn) and aside both keep enough clearance; the plan took straight back,
    the least turning, and herded the agent 35 m from its goal. It now takes the way
    out that does not turn its back on the goal: aside, on the goal's side."""
    p = Params()
    geo = []
    for bx, by in ((-1.5, 0.4), (-1.5, -0.4)):
        d = math.hypot(bx, by)
        geo.append((-bx, -by, d, d, 0.37, 0.0, True, True, 0.3))
    for goal_at, aside in ((175.0, 90.0), (185.0, 270.0)):  # just north, just south of west
        g = (math.cos(math.radians(goal_at)), math.sin(math.radians(goal_at)))
        for theta in (math.pi, 0.0, 2.5):  # facing its goal, facing away, between
            a, sp = dec._escape_plan(geo, theta, p.u_max, p.omega_max, p.d_m, 5.0, None, *g)
            assert (round(math.degrees(a)), sp) == (aside, p.u_max)
            # without a goal (at it), the least turning of the clear ways, as before
            a0, sp0 = dec._escape_plan(geo, theta, p.u_max, p.omega_max, p.d_m, 5.0)
            assert sp0 == p.u_max and round(math.degrees(a0)) in (0, 320)
            brute = dict((c, key) for key, c in _plan_brute(geo, theta, p, 5.0, g))
            assert brute[(a, sp)][0] >= dec._PLAN_ENOUGH
            assert brute[(a0, sp0)][0] >= dec._PLAN_ENOUGH and brute[(a0, sp0)][2] == 0.0


def _scan(family, seed, *overrides, channel="ideal"):
    from bench import scan

    text = scan.to_toml(f"{family}-{seed}", seed, scan.FAMILIES[family](seed),
                        scan.CHANNELS[channel])
    data = tomllib.loads(text)
    for o in overrides:
        key, value = o.split("=")
        data.setdefault("robust", {})[key.split(".")[1]] = float(value)
    return simulate(parse_scenario(data, f"{family}:{seed}")).summary


@pytest.mark.slow
@pytest.mark.parametrize(("family", "seed"), [("crowd-many-b", 16), ("crowd-fast-b", 39)])
def test_the_planned_escape_clears_class_b_pile_ups(family, seed):
    """Fresh seeds of the independent scan (bench.scan, ideal channel) in which an agent
    caught by three or four converging class-B backed away ahead of them at the law's
    speed and was hit; the plan finds the way out sideways at u_max. On 778 crowd runs
    the violating ones went 5 -> 1 (docs/reliability.md §2, the pincer escape)."""
    before = _scan(family, seed, "robust.escape_horizon=0")
    assert before["violations"] > 0
    s = _scan(family, seed)
    assert s["violations"] == 0 and s["collisions"] == 0
    assert s["converged"] == s["agents"]["A"]


def test_the_escape_plans_warm_start_and_pruning_change_no_plan():
    """_escape_plan scores the last period's plan first and drops candidates that
    cannot beat it, and leaves out neighbours too far to matter: the same answer with
    any seed, a fitting one, a stale one or none."""
    rng = np.random.default_rng(8)
    p = Params()
    for _ in range(400):
        geo = []
        for _k in range(int(rng.integers(1, 10))):
            is_b = rng.random() < 0.5
            a, d = rng.uniform(-math.pi, math.pi), rng.uniform(0.8, 4.5)
            th = rng.uniform(-math.pi, math.pi)
            sp = 0.0 if rng.random() < 0.1 else rng.uniform(-1, 1) * (0.4 if is_b else 1.0)
            geo.append((d * math.cos(a), d * math.sin(a), d, d, sp * math.cos(th),
                        sp * math.sin(th), is_b, is_b, 0.3))
        theta = rng.uniform(-math.pi, math.pi)
        ga = rng.uniform(-math.pi, math.pi)  # the way to the goal (none in a fifth)
        g = (0.0, 0.0) if rng.random() < 0.2 else (math.cos(ga), math.sin(ga))
        plain = dec._escape_plan(geo, theta, p.u_max, p.omega_max, p.d_m, 5.0, None, *g)
        stale = (2 * math.pi * int(rng.integers(0, 36)) / 36, float(rng.choice([1.0, 0.5])))
        for seed in (plain, stale, (0.123, 1.0)):
            assert dec._escape_plan(geo, theta, p.u_max, p.omega_max, p.d_m, 5.0,
                                    seed, *g) == plain


def _b(nid, x, y, th, sp):
    return Neighbour(nid, x, y, th, sp, 0.0, True, False, False, sp)


def test_a_class_b_out_of_view_is_tracked_for_the_escape_horizon():
    """Memory.tracks keeps each class-B sensed, where it was and its velocity, ages the
    ones out of view by the control period and forgets them after escape_horizon."""
    p, rb = Params(), Robust(escape_horizon=1.0)
    mem = Memory(period=0.1)
    goal = Goal.make(5.0, 0.0, 0.0)
    decide(0.0, 0.0, 0.0, goal, [_b("b07", 1.0, 0.5, math.pi / 2, 0.2)], p, rb, mem)
    bx, by, vx, vy, age = mem.tracks["b07"]
    assert (bx, by, age) == (1.0, 0.5, 0.0)
    assert vx == pytest.approx(0.0, abs=1e-12) and vy == pytest.approx(0.2)
    for k in range(1, 11):
        decide(0.0, 0.0, 0.0, goal, [], p, rb, mem)
        assert mem.tracks["b07"][4] == pytest.approx(0.1 * k)
        assert mem.tracks["b07"][:4] == (bx, by, vx, vy)
    decide(0.0, 0.0, 0.0, goal, [], p, rb, mem)
    assert mem.tracks == {}
    # back in view: tracked afresh; with escape_horizon = 0 nothing is tracked
    decide(0.0, 0.0, 0.0, goal, [_b("b07", 1.0, 0.5, 0.0, 0.2)], p, rb, mem)
    assert mem.tracks["b07"][4] == 0.0
    mem0 = Memory(period=0.1)
    decide(0.0, 0.0, 0.0, goal, [_b("b07", 1.0, 0.5, 0.0, 0.2)], p,
           Robust(escape_horizon=0.0), mem0)
    assert mem0.tracks == {}


def test_the_plan_sees_tracked_class_b_where_they_are_now():
    """_with_tracks adds each class-B out of view at its extrapolated position, as a
    class-B geo item; one whose track puts it within the sensing range, where it would
    be in view, is dropped; those in view are not added twice."""
    mem = Memory(period=0.05)
    mem.tracks = {"b01": (3.0, 0.0, -0.2, 0.0, 2.0),   # now at (2.6, 0): out of view
                  "b02": (1.5, 0.0, -0.2, 0.0, 2.0),   # now at (1.1, 0): it would be seen
                  "b03": (0.0, 1.0, 0.0, 0.1, 0.0)}    # in view
    seen = [_b("b03", 0.0, 1.0, math.pi / 2, 0.1)]
    geo = [(0.0, -1.0, 1.0, 1.0, 0.0, 0.1, True, True, 0.1)]
    out = dec._with_tracks(geo, seen, mem, 0.0, 0.0, 1.25)
    assert out[0] == geo[0] and len(out) == 2
    rx, ry, d, de, kvx, kvy, heavy, is_b, _s = out[1]
    assert (rx, ry) == pytest.approx((-2.6, 0.0)) and d == de == pytest.approx(2.6)
    assert (kvx, kvy) == (-0.2, 0.0) and heavy and is_b
    assert set(mem.tracks) == {"b01", "b03"}


@pytest.mark.slow
def test_the_planned_escape_sees_class_b_out_of_view():
    """Random 24 A + 6 B crowd 242 (tests.support.gen, ideal channel): a08, parked,
    escaped b03 and b04 and had b00 coming; b04 went in and out of view at R_c = 1.25 m
    and, without the tracks, the plan turned a08 towards it every other period, so it
    stood until all three hit it. With them, no violation."""
    from tests.support.gen import random_crossing

    sc = random_crossing(242, n=24, n_b=6, duration=120.0)
    s = simulate(sc).summary
    assert s["violations"] == 0 and s["collisions"] == 0
    real = dec._with_tracks
    try:
        dec._with_tracks = lambda geo, *_a: geo
        before = simulate(sc).summary
    finally:
        dec._with_tracks = real
    assert before["violations"] > 0


def _behind_pair():
    """Two class-B closing from behind-left and behind-right, in their bands (the law's
    bounds (25) then say forwards)."""
    out = []
    for k, a in enumerate((2.6, -2.6)):
        bx, by = 1.05 * math.cos(a), 1.05 * math.sin(a)
        out.append(Neighbour(f"b{k}", bx, by, math.atan2(-by, -bx), 0.2, 0.0, True, False,
                             False, 0.2))
    return out


def test_a_planned_escape_drives_at_the_plans_speed_bounds_or_not(monkeypatch):
    """Aligned with its plan, the agent drives at the plan's speed even where the
    law's bounds (met, here: both class-B behind say forwards) would clip it: they
    drove random crowd 242's a08 forwards along the way its plan had found closed.
    (The guard is off here: it is a separate layer, and has the last word.)"""
    p, rb = Params(), Robust(guard_horizon=0.0)
    goal = Goal.make(10.0, 0.0, 0.0)
    monkeypatch.setattr(dec, "_escape_search", lambda geo, theta, *a: (wrap(theta + math.pi),
                                                                      p.u_max))
    mem = Memory()
    mem.escape = True
    d = decide(0.0, 0.0, 0.0, goal, _behind_pair(), p, rb, mem)
    assert mem.n_escape == 1 and mem.n_dropped == 0  # escaping, the bounds met
    assert d.u == -p.u_max and math.cos(d.phi) > 0.99  # backwards, as planned
    # the bounds themselves: the same neighbours, no escape, the law's speed is forwards
    d0 = decide(0.0, 0.0, 0.0, goal, _behind_pair(), p, rb, Memory())
    assert d0.u > 0.0
    # not yet aligned: u = 0 clipped into the bounds, so forwards here
    monkeypatch.setattr(dec, "_escape_search", lambda geo, theta, *a: (wrap(theta + 2.0),
                                                                      p.u_max))
    mem = Memory()
    mem.escape = True
    d = decide(0.0, 0.0, 0.0, goal, _behind_pair(), p, rb, mem)
    assert d.u > 0.0


@pytest.mark.parametrize("period", [0.05, 0.1, 0.02])
def test_a_planned_escape_turns_as_planned(monkeypatch, period):
    """The plan scores each way out as a turn in place at up to ω_max and then straight
    on, so the agent turns so as to face the plan within one control period, at ω_max
    where that is too far; it stands while more than _PLAN_ALIGN off, and drives at the
    plan's speed within it. (The heading law's exponential approach, k_ω_b = 4/s,
    stood a parked agent still while the way out closed: the triple pincer of
    test_a_pincer_of_class_b at 0.3 m/s was hit at 0.51 m.)"""
    p, rb = Params(), Robust(guard_horizon=0.0)
    goal = Goal.make(10.0, 0.0, 0.0)
    for turn in (0.4, -0.4, 0.6, 1.5, -1.5, 0.3, -0.1, 0.02):
        monkeypatch.setattr(dec, "_escape_search",
                            lambda geo, theta, *a, turn=turn: (wrap(theta + turn), p.u_max))
        mem = Memory(period)
        mem.escape = True
        d = decide(0.0, 0.0, 0.0, goal, _behind_pair(), p, rb, mem)
        assert mem.n_escape == 1
        assert d.phi == pytest.approx(turn)
        assert d.omega == pytest.approx(max(-p.omega_max, min(p.omega_max, turn / period)))
        # standing (u = 0 within the bounds, which say forwards here) until aligned
        assert (d.u == p.u_max) if abs(turn) < dec._PLAN_ALIGN else (d.u < p.u_max)
    # not escaping, the heading law steers as before
    d = decide(0.0, 0.0, 0.0, goal, _behind_pair(), p, rb, Memory(period))
    assert abs(d.omega) < p.omega_max


def test_the_plane_choice_leaves_a_planned_escape_alone(monkeypatch):
    """With old information (Memory.stale) the plane choice re-picks heading and speed
    along the field or the escape; not while the escape plans: on the bad channel it
    turned crowd-many-b 16's planned way out into a wobble until three class-B hit."""
    p, rb = Params(), Robust(guard_horizon=0.0)
    goal = Goal.make(10.0, 0.0, 0.0)
    plan_dir = wrap(math.pi + 0.1)
    monkeypatch.setattr(dec, "_escape_search", lambda geo, theta, *a: (plan_dir, p.u_max))
    mem = Memory()
    mem.escape = True
    mem.stale = True
    d = decide(0.0, 0.0, 0.0, goal, _behind_pair(), p, rb, mem)
    assert mem.n_escape == 1 and mem.n_plane == 0
    assert d.phi == pytest.approx(wrap(plan_dir + math.pi))  # backwards along the plan
    # with the opening-rate escape (no plan) the plane choice still applies
    mem = Memory()
    mem.escape = True
    mem.stale = True
    decide(0.0, 0.0, 0.0, goal, _behind_pair(), p, Robust(guard_horizon=0.0,
                                                          escape_horizon=0.0), mem)
    assert mem.n_plane == 1


@pytest.mark.slow
@pytest.mark.parametrize("seed", [16, 15])
def test_a_planned_escape_on_the_bad_channel(seed):
    """bench.scan crowd-many-b on the bad channel (0.3 s / 0.1 s / 50 % with bursts).
    16: a09 escaped three slow class-B with a plan, and the plane choice, on its old
    information, re-picked heading and speed every period; it wobbled at 0.2-0.5 m/s
    until they hit it. 15: with the plan left alone, a09's escape ended when the second
    class-B stopped closing, with three within 1 m; the guard then held it all but
    still until they hit. The escape now goes on while one closes and the way to the
    goal closes too. No violation in either."""
    s = _scan("crowd-many-b", seed, channel="bad")
    assert s["violations"] == 0 and s["collisions"] == 0
    assert s["converged"] == s["agents"]["A"]


def test_the_way_to_the_goal_closes_on_a_class_b_crossing_it():
    """_way_closes scores the straight run to the goal at u_max as the plan scores its
    moves: a class-B about to cross it closes it, one driving away does not."""
    p = Params()
    goal = Goal.make(6.0, 0.0, 0.0)
    # at (2, -1) driving north at 0.3 m/s: 0.4 m off the line when the agent gets there
    d = math.hypot(2.0, 1.0)
    crossing = [(-2.0, 1.0, d, d, 0.0, 0.3, True, True, 0.3)]
    away = [(-2.0, 1.0, d, d, 0.0, -0.3, True, True, 0.3)]
    assert dec._way_closes(crossing, 0.0, 0.0, 0.0, goal, p.u_max, p.omega_max, p.d_m, 5.0)
    assert not dec._way_closes(away, 0.0, 0.0, 0.0, goal, p.u_max, p.omega_max, p.d_m,
                               5.0)
    assert not dec._way_closes([], 0.0, 0.0, 0.0, goal, p.u_max, p.omega_max, p.d_m, 5.0)


def test_a_planned_escape_goes_on_while_the_way_to_the_goal_closes(monkeypatch):
    """Escaping with a plan and one class-B still closing: the escape goes on while
    the way to the goal closes, and ends once it is clear."""
    p, rb = Params(), Robust(guard_horizon=0.0)
    goal = Goal.make(-6.0, 0.0, 0.0)  # straight behind the pair's closing one
    one = [_behind_pair()[0]]
    for closes, escaping in ((True, True), (False, False)):
        monkeypatch.setattr(dec, "_way_closes", lambda *a, c=closes: c)
        mem = Memory()
        mem.escape = True
        mem.plan = (0.0, p.u_max)  # planned the period before
        decide(0.0, 0.0, 0.0, goal, one, p, rb, mem)
        assert mem.escape is escaping and mem.n_escape == int(escaping)
        assert (mem.plan is not None) is escaping
    # not planned the period before (the opening-rate escape): the second class-B rule
    monkeypatch.setattr(dec, "_way_closes", lambda *a: True)
    mem = Memory()
    mem.escape = True
    decide(0.0, 0.0, 0.0, goal, one, p, rb, mem)
    assert not mem.escape


@pytest.fixture
def class_a_horizon():
    """Set the plan's class-A horizon (_PLAN_A_HORIZON, s) in both kernels; restored after."""
    old = dec._PLAN_A_HORIZON

    def set_to(value):
        dec._PLAN_A_HORIZON = value
        dec._configure_fast()

    yield set_to
    set_to(old)


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "channel"), [(9632, "ideal"), (9704, "ideal"),
                                               (9748, "mid")])
def test_the_plan_lets_class_a_react(class_a_horizon, monkeypatch, seed, channel):
    """bench.scan circle-b, fresh seeds. Holding the class-A pressing on an agent to
    their velocity for 1 s, the plan ruled out every way out (9704: a12's best planned
    clearance 0.02-0.08 m below d_m from 24.8 s, the plan flipping between 50° and 170°)
    while they backed off as (24) has them do, and a class-B hit (0.79-0.80 m); over
    0.8 s it gets out (docs/reliability.md §2, "the plan lets class-A react"). (9737, a
    fourth, is clean at 1 s too since the plan stopped turning its back on the goal.)"""
    assert dec._PLAN_A_HORIZON == 0.8
    s = _scan("circle-b", seed, channel=channel)
    assert s["violations"] == 0 and s["collisions"] == 0
    assert s["converged"] == s["agents"]["A"]
    # (a jam as a pincer's jaw, since, clears these at 1 s too: measured without it)
    monkeypatch.setattr(dec, "_JAM_JAW", False)
    s = _scan("circle-b", seed, channel=channel)
    assert s["violations"] == 0 and s["collisions"] == 0
    class_a_horizon(1.0)
    before = _scan("circle-b", seed, channel=channel)
    assert before["collisions"] > 0


def test_one_class_b_closing_on_a_jammed_agent_is_a_pincer(monkeypatch):
    """One class-B closing from ahead and a class-A closing from behind contradict the
    law's bounds (squeezed). Jammed (jam_time in the conflict with no progress), the
    agent escapes along a planned way out, as between two class-B; not jammed, it
    does not (one class-B on a squeezed agent, jammed or not, tipped clean runs)."""
    p, rb = Params(), Robust()
    goal = Goal.make(5.0, 0.0, 0.0)
    nbrs = [Neighbour("b0", 0.88, 0.0, math.pi, 0.3, 0.0, True, False, False, 0.3),
            Neighbour("a1", -0.85, 0.0, 0.0, 0.5, 0.0, False, False, False, p.u_max)]
    for jam, escapes in ((0.0, False), (p.jam_time - 0.5, False), (p.jam_time, True)):
        if escapes:
            monkeypatch.setattr(dec, "_JAM_JAW", False)  # off: no escape
            mem = Memory()
            decide(0.0, 0.0, 0.0, goal, nbrs, p, rb, mem)
            mem.jam = jam
            decide(0.0, 0.0, 0.0, goal, nbrs, p, rb, mem)
            assert not mem.escape and mem.n_dropped >= 1
            monkeypatch.setattr(dec, "_JAM_JAW", True)
        mem = Memory()
        decide(0.0, 0.0, 0.0, goal, nbrs, p, rb, mem)  # into the conflict
        mem.jam = jam
        d = decide(0.0, 0.0, 0.0, goal, nbrs, p, rb, mem)
        assert mem.n_dropped >= 1  # squeezed either way
        assert mem.escape is escapes and mem.n_escape == int(escapes)
        assert (mem.plan is not None) is escapes
        if escapes:  # out sideways, at u_max, neither towards b0 nor back into a1
            assert abs(math.cos(mem.plan[0])) < 0.5 and mem.plan[1] == p.u_max
            assert d.phi == mem.plan[0]


@pytest.mark.slow
@pytest.mark.parametrize(("family", "seed", "channel"), [
    ("circle-b", 9727, "mid"), ("circle-b", 9721, "ideal"), ("circle-b", 9817, "mid"),
    ("crowd", 9838, "mid")])
def test_a_class_b_closing_on_a_jam_is_escaped(monkeypatch, family, seed, channel):
    """bench.scan, fresh seeds, each touching with the escape for two class-B only.
    circle-b 9727 (0.2 s / 30 %): a15 boxed by three jammed class-A 0.9-1.1 m off while
    the single class-B b00 closed at 0.33 m/s from 25.5 s, the guard and the plane
    choice steering, to 0.785 m. 9721: a08 between b03 and b02, the plan flipping
    between north and south (the known flip) to 0.792 m. 9817 (0.2 s / 30 %): three
    class-B converging on a00 jammed among five class-A, to 0.567 m. crowd 9838 (0.2 s
    / 30 %): 0.781 m. With one class-B closing on a jammed agent taken as a pincer, all
    clean and all home (docs/reliability.md §2)."""
    s = _scan(family, seed, channel=channel)
    assert s["violations"] == 0 and s["collisions"] == 0
    assert s["converged"] == s["agents"]["A"]
    monkeypatch.setattr(dec, "_JAM_JAW", False)
    assert _scan(family, seed, channel=channel)["collisions"] > 0


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known: class-B pincers (docs/reliability.md §2 and "
                   "§4.5)")
@pytest.mark.parametrize(("seed", "channel"), [(9649, "ideal"), (9817, "ideal")])
def test_known_class_b_pincers_of_fresh_seeds(seed, channel):
    """bench.scan circle-b. 9649, ideal channel: a single class-B, b03, drives at 0.35
    m/s into a07, boxed in by three class-A 0.85-0.95 m off, 1.2 s after coming into
    view (R_c = 1.25 m): flagged jammed, but its jam clock restarts with every bit of
    progress (under 1 s through the squeeze), so not a pincer for the escape; the guard's
    grid of constant (u, ω) finds nothing better than 0.745 m, though a search over
    sequences of them, against the paths the others took, keeps 0.84 m from 27.9 s.
    9817, ideal (new with the escape for one class-B on a jammed agent; clean before,
    0.790 m): not traced. Held here so that a cure shows up (the test then XPASSes,
    and fails for it)."""
    s = _scan("circle-b", seed, channel=channel)
    assert s["violations"] == 0 and s["collisions"] == 0


@pytest.mark.slow
def test_an_agent_ahead_of_two_class_b_is_not_herded_off(monkeypatch):
    """bench.scan circle-b 9824, ideal channel: a10 stayed 1.1 m ahead of b02 (0.37 m/s,
    with b03 at 0.36 m/s beside it on a parallel line, its goal behind them) from 35 s
    and was driven 35 m from its goal before it turned back at 105 s, 18 m short at
    150 s: of its periods in 35-105 s, 952 plane-steered and 391 escaping, and each time
    it turned for its goal the plan backed it straight away ahead of them (among ways
    out with enough clearance, straight back is the fastest and the least turning). The
    plan now prefers a way that does not turn its back on the goal; all home."""
    s = _scan("circle-b", 9824)
    assert s["violations"] == 0 and s["collisions"] == 0
    assert s["converged"] == s["agents"]["A"]
    # the plan blind to the goal (as before, and without a jam as a pincer's jaw,
    # which came after and gets it home too): herded again
    monkeypatch.setattr(dec, "_JAM_JAW", False)
    plan = dec._fast.escape_plan if dec._kernel == "c" else dec._escape_plan
    monkeypatch.setattr(dec, "_escape_search", lambda *a: plan(*a[:7], 0.0, 0.0))
    s = _scan("circle-b", 9824)
    assert s["converged"] < s["agents"]["A"]


@pytest.mark.slow
def test_a_pincer_of_a_perturbed_paper_20_classb():
    """Perturbed paper-20-classB 40 at 0.2 s / 0.05 s / 30 %: clean with the plan's
    class-A horizon at 1 s, a class-B at 0.795 m at 0.8 s (not traced); clean again
    with one class-B closing on a jammed agent taken as a pincer."""
    from protocol.scenario import load_scenario
    from tests.support.gen import perturbed_starts

    sc = load_scenario("paper-20-classB", ["channel.delay=0.2", "channel.jitter=0.05",
                                           "channel.loss=0.3"])
    s = simulate(perturbed_starts(sc, 40)).summary
    assert s["violations"] == 0 and s["collisions"] == 0


@pytest.mark.slow
def test_a_returning_agent_among_class_b_keeps_its_held_conflict_speed():
    """bench.scan crowd-many-b 9676, ideal channel: with a pushed-off agent's u_iε
    floored at u_c under class-B too, a01 returned at u_c instead of 0.021 m/s among
    eight circling class-B and ran into a pincer of three of them (0.68 m). The floor
    is off with a class-B in view (docs/protocol.md §12.1)."""
    s = _scan("crowd-many-b", 9676)
    assert s["violations"] == 0 and s["collisions"] == 0
    assert s["min_distance"]["AB"] > 0.85

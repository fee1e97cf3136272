"""Stepping aside (protocol/decision.py, docs/protocol.md §8): the jam flag an agent
broadcasts, who makes way for a jammed neighbour and how, and a wall of parked
agents that a field alone cannot get through."""

from __future__ import annotations

import functools
import math
import tomllib

import pytest

from protocol.decision import (
    _ASIDE_OFF,
    _JAM_GRACE,
    _PIN_REST,
    _PIN_TIME,
    _YIELD_JAMMED,
    Goal,
    Heard,
    Memory,
    Neighbour,
    Sensed,
    _out_of_the_way,
    build_neighbours,
    decide,
)
from protocol.params import Params, Robust
from protocol.scenario import parse_scenario
from tests.support.gen import PARAMS, random_crossing
from world.sim import simulate

P = Params(jam_time=1.0)
R = Robust(inflate=False)
HOME = Goal.make(0.0, 0.0, 0.0)  # a parked agent sits on it
FAR = Goal.make(10.0, 0.0, 0.0)


def nb(x, y, jam=False, nid="k", theta=math.pi, u=0.0):
    return Neighbour(nid, x, y, theta, u, 0.0, False, False, False, P.u_max, 0.0, False, False,
                     jam)


def parked(owner="p"):
    m = Memory(0.05, owner)
    m.arrived = True
    return m


def step(nbrs, memory, x=0.0, y=0.0, theta=0.0, goal=HOME, params=P):
    return decide(x, y, theta, goal, nbrs, params, R, memory)


def test_a_stuck_agent_says_it_is_jammed_until_its_conflict_ends():
    m = Memory(0.05, "a")
    ahead = [nb(0.95, 0.05)]
    flags = [step(ahead, m, goal=FAR).jam for _ in range(25)]  # held still: no progress
    assert not any(flags[:19]) and all(flags[20:])  # jam_time = 1 s = 20 periods
    assert m.jammed
    # the flag stays on while the conflict lasts, even after some progress
    assert step(ahead, m, x=0.11, goal=FAR).jam
    # and goes when nobody is within d_c any more
    assert not step([nb(1.3, 0.0)], m, goal=FAR).jam and not m.jammed
    assert not step([], m, goal=FAR).jam


@pytest.mark.parametrize("age, gx, says", [(0.05, 0.2, True), (0.3, 0.2, False),
                                           (0.3, 0.5, True)])
def test_jammed_next_to_its_goal_on_stale_information_an_agent_does_not_say_so(age, gx, says):
    """Within 0.3 m of its goal (where neighbours parked beside it would step aside)
    and with some neighbour's information at least robust.plane_age old, a jammed agent
    keeps its jam to itself: on lossy channels parked neighbours on goals about 1.05 m
    apart otherwise pushed each other off in turn (bench.scan ring 9405 at 0.3 s / 50 %
    + bursts: 11 of 18 home at 150 s, 17 with this). On a perfect channel information is
    one control period old, and nothing changes; farther from its goal, nothing either."""
    m = Memory(0.05, "a")
    k = nb(0.95, 0.05)._replace(age=age)
    flags = [step([k], m, goal=Goal.make(gx, 0.0, 0.0)).jam for _ in range(30)]
    assert m.jammed  # the jam itself is kept (the swirl and the stall clock read it)
    assert all(flags[21:]) if says else not any(flags)


def test_a_stall_survives_wobbling_across_d_c_but_not_progress_or_time():
    """Stalled at the edge of a neighbour's d_c, an agent crosses it every second or
    so, and its jam restarts each time (8 agents crossing 4 obstacles: the one that
    should step aside for a jammed neighbour never jammed for 2 × jam_time). The
    stall clock that the id rule reads goes on through _JAM_GRACE out of d_c."""
    m = Memory(0.05, "a")
    for k in range(80):  # 0.75 s within d_c, 0.25 s just outside, over and over
        step([nb(0.95 if k % 20 < 15 else 1.25, 0.05)], m, goal=FAR)
    assert m.jam < P.jam_time and m.stall >= 3.9
    # progress out of d_c ends it
    step([nb(1.45, 0.0)], m, x=0.2, goal=FAR)
    assert m.stall == 0.0
    # and so does staying out of d_c for longer than _JAM_GRACE
    m = Memory(0.05, "a")
    for _ in range(30):
        step([nb(0.95, 0.05)], m, goal=FAR)
    grace = round(_JAM_GRACE / 0.05)
    stalls = [step([nb(1.25, 0.05)], m, goal=FAR) and m.stall for _ in range(grace + 2)]
    assert all(v > 0.0 for v in stalls[:grace - 1]) and stalls[-1] == 0.0


def test_a_stalled_agent_with_the_larger_id_steps_aside_though_its_jam_restarts():
    m = Memory(0.05, "z")
    jammed = [nb(0.95, 0.05, jam=True, nid="a")]
    out = [nb(1.25, 0.05, jam=True, nid="a")]
    yielded = False
    for k in range(int(2.5 * _YIELD_JAMMED * P.jam_time / 0.05)):
        step(jammed if k % 20 < 15 else out, m, goal=FAR)
        yielded = yielded or m.n_yield > 0
    assert m.jam < _YIELD_JAMMED * P.jam_time and yielded


def test_a_parked_agent_stays_put_for_a_neighbour_that_is_not_jammed():
    m = parked()
    d = step([nb(1.0, 0.2)], m)
    assert d.u == 0.0 and m.yield_t == 0.0 and m.n_yield == 0


def test_a_parked_agent_steps_aside_for_a_jammed_neighbour():
    m = parked()
    k = nb(1.0, 0.2, jam=True)
    d = step([k], m, theta=math.pi)  # already facing away from k
    assert m.yield_t > 0.0 and m.n_yield == 1
    assert d.u == pytest.approx(P.yield_speed)
    assert not d.jam  # making way is not being jammed
    # it drives away from k: the field without its goal term is k's node alone
    assert d.phi == pytest.approx(math.atan2(-0.2, -1.0))
    # facing k instead, the speed law does not let it close in
    toward = step([k], parked(), theta=math.atan2(0.2, 1.0))
    assert toward.u <= P.yield_speed


def _aside_for(seconds, k, theta=math.pi):
    m = parked()
    m.aside = seconds - m.period  # this call adds its period
    return step([k], m, theta=theta), m


def test_stepping_aside_for_long_it_leaves_a_jammed_neighbour_s_line_of_travel():
    k = nb(1.0, 0.2, jam=True)  # coming its way (heading π)
    d, m = _aside_for(_ASIDE_OFF - 0.05, k)
    assert d.phi == pytest.approx(math.atan2(-0.2, -1.0)) and m.aside < _ASIDE_OFF
    # after _ASIDE_OFF without a break: k's node moved to the perpendicular's foot,
    # off k's line, not along it
    d, m = _aside_for(_ASIDE_OFF, k)
    assert d.phi == pytest.approx(-math.pi / 2) and d.u == pytest.approx(P.yield_speed)
    # behind k (k heading away, θ = 0) straight away from it is out of its way
    d, _ = _aside_for(_ASIDE_OFF, nb(1.0, 0.2, jam=True, theta=0.0))
    assert d.phi == pytest.approx(math.atan2(-0.2, -1.0))
    # on k's line, to k's left (its heading π: the −y side)
    d, _ = _aside_for(_ASIDE_OFF, nb(1.0, 0.0, jam=True))
    assert d.phi == pytest.approx(-math.pi / 2)
    # only a jammed class-A within d_c that we stand ahead of has its node moved
    def geo_of(n, de=None, is_b=False):
        rx, ry = -n.x, -n.y
        d = math.hypot(rx, ry)
        return (rx, ry, d, d if de is None else de, 0.0, 0.0, is_b, is_b, 0.5)

    cases = [(k, geo_of(k), True), (nb(1.0, 0.2), geo_of(nb(1.0, 0.2)), False),
             (k, geo_of(k, de=P.d_c + 0.01), False), (k, geo_of(k, is_b=True), False),
             (nb(1.0, 0.2, jam=True, theta=0.0), geo_of(k), False)]
    for n, g, moved in cases:
        out = _out_of_the_way([g], [n], P.d_c)
        assert (out[0] != g) is moved, (n, g)
        assert out[0][2:] == g[2:] and math.hypot(*out[0][:2]) == pytest.approx(g[2])
    # the clock: one period per call while stepping aside, cleared when it stops
    m = parked()
    for _ in range(3):
        step([k], m, theta=math.pi)
    assert m.aside == pytest.approx(3 * m.period)
    step([], m, theta=math.pi)
    assert m.aside == 0.0


def test_stepping_aside_that_does_not_move_the_agent_is_given_up_for_a_while():
    k = nb(1.0, 0.2, jam=True)
    m = parked()
    calls = 0
    while m.aside_rest == 0.0 and calls < 1000:  # held where it is: pinned
        d = step([k], m, theta=math.pi)
        calls += 1
    n = round(_PIN_TIME / m.period)
    assert calls in (n, n + 1) and m.n_yield == calls - 1
    assert m.aside_rest == _PIN_REST and m.aside == 0.0 and m.yield_t == 0.0
    assert d.u == 0.0  # parked, not stepping aside: it stays on its goal
    for _ in range(round(_PIN_REST / m.period) - 1):
        d = step([k], m, theta=math.pi)
        assert d.u == 0.0
    assert m.n_yield == calls - 1
    step([k], m, theta=math.pi)
    step([k], m, theta=math.pi)
    assert m.n_yield == calls  # rested: it steps aside again
    # where stepping aside moves it (1 cm a period here, k following), it goes on
    m = parked()
    for i in range(3 * n):
        step([nb(1.0 - 0.01 * i, 0.2, jam=True)], m, x=-0.01 * i, theta=math.pi)
    assert m.aside_rest == 0.0 and m.n_yield == 3 * n


@functools.cache
def _pocket_run() -> dict:
    """bench.scan swap 53 on the 0.2 s / 30 % channel (class-A only), its summary."""
    import tomllib

    from bench import scan

    seed = 53
    text = scan.to_toml(f"swap-{seed}", seed, scan.FAMILIES["swap"](seed), scan.CHANNELS["mid"])
    return simulate(parse_scenario(tomllib.loads(text), "swap-53")).summary


@pytest.mark.slow
def test_the_pocket_run_keeps_every_distance():
    s = _pocket_run()
    assert s["violations"] == 0 and s["collisions"] == 0


@pytest.mark.slow
def test_a_pocket_of_parked_agents_unties():
    """swap 53 at 0.2 s / 30 %: 15 of 18 arrived, in 200 s and in 400 s. a14, stepping
    aside for the jammed a13 between two parked agents, turned on the spot from 50 s on
    (the field of its neighbours without the goal term points nowhere in particular
    there, and a13's goal is 0.63 m from it). With the parked ones hedged for one
    control period instead of the whole delay (build_neighbours), a13 gets in."""
    s = _pocket_run()
    assert s["converged"] == s["agents"]["A"] == 18


def test_stepping_aside_holds_a_moment_then_the_agent_drives_home():
    m = parked()
    step([nb(1.0, 0.0, jam=True)], m, theta=math.pi)
    # pushed 0.3 m away; the jammed neighbour has gone beyond d_c but is still sensed
    gone = [nb(2.3 - 0.3, 0.0, jam=True)]
    held = [step(gone, m, x=-0.3, theta=math.pi) for _ in range(19)]
    assert all(d.u == 0.0 for d in held)  # waits: nobody to make way for, not back yet
    back = [step(gone, m, x=-0.3, theta=0.0) for _ in range(3)]
    assert m.yield_t <= 0.0
    assert back[-1].u > 0.0 and math.cos(back[-1].phi) > 0.9  # heads back to its goal


def test_a_parked_agent_keeps_its_place_when_a_class_b_is_near():
    m = parked()
    b = Neighbour("o", -1.0, 1.0, 0.0, 0.3, 0.0, True, False, False, 0.3)
    d = step([nb(1.0, 0.2, jam=True), b], m, theta=math.pi)
    assert m.yield_t == 0.0 and m.n_yield == 0
    assert d.u == 0.0 or d.u != P.yield_speed
    # a class-A that fell silent (a dead robot) is no reason to keep still
    m = parked()
    step([nb(1.0, 0.2, jam=True), b._replace(silent=True, u=0.0)], m, theta=math.pi)
    assert m.yield_t > 0.0 and m.n_yield == 1


def test_yield_speed_zero_is_the_paper_parked_agents_never_move_on_their_own():
    p = Params(jam_time=1.0, yield_speed=0.0)
    m = parked()
    d = step([nb(1.0, 0.2, jam=True)], m, theta=math.pi, params=p)
    assert d.u == 0.0 and m.n_yield == 0


def test_an_agent_nearly_home_steps_aside_too():
    m = Memory(0.05, "p")
    d = step([nb(0.8, 0.2, jam=True)], m, x=-0.2, theta=math.pi)
    assert m.yield_t > 0.0 and d.u == pytest.approx(P.yield_speed)
    # far from its goal it does not
    m2 = Memory(0.05, "p")
    step([nb(0.8, 0.2, jam=True)], m2, x=-0.2, theta=math.pi, goal=FAR)
    assert m2.yield_t == 0.0


def test_of_two_jammed_agents_the_larger_id_makes_way_after_twice_jam_time():
    def jammed_pair(owner, other):
        m = Memory(0.05, owner)
        k = nb(0.95, 0.05, jam=True, nid=other)
        out = [step([k], m, goal=FAR) for _ in range(45)]
        return m, out
    m_big, out_big = jammed_pair("a2", "a1")
    m_small, out_small = jammed_pair("a1", "a2")
    assert m_small.n_yield == 0 and all(d.jam for d in out_small[20:])
    assert m_big.n_yield > 0
    # not before 2 × jam_time (40 periods), and then it stops saying it is jammed
    assert all(d.jam for d in out_big[20:39]) and not out_big[-1].jam


def test_the_jam_flag_travels_from_message_to_neighbour():
    p, rb = Params(), Robust()
    heard = {"k": Heard(9.95, 1.0, 0.0, math.pi, 0.0, False, False, True)}
    sensed = [Sensed("k", 1.0, 0.0, math.pi, 0.0, False, 10.0)]
    (n,) = build_neighbours(10.0, 0.0, 0.0, p, rb, heard, sensed, self_id="i", memory=Memory())
    assert n.jam is True
    (f,) = build_neighbours(10.0, 0.0, 0.0, p, rb, heard, None, self_id="i")  # field mode
    assert f.jam is True
    heard["k"] = heard["k"]._replace(jam=False)
    (n,) = build_neighbours(10.0, 0.0, 0.0, p, rb, heard, sensed, self_id="i", memory=Memory())
    assert n.jam is False


def _wall(yield_speed: float | None) -> dict:
    # Five parked agents 1.7 m apart in a line: no gap is wide enough for a field
    # (19) to pass (about 2 d_c), yet each is wider than d_m. One agent must cross.
    agents = [{"id": f"p{k}", "class": "A", "start": [0.0, 1.7 * (k - 2) + 0.01, math.pi / 2],
               "goal": [0.0, 1.7 * (k - 2), math.pi / 2]} for k in range(5)]
    agents.append({"id": "a0", "class": "A", "start": [-4.0, 0.4, 0.0],
                   "goal": [4.0, 0.3, 0.0]})
    params = dict(PARAMS)
    if yield_speed is not None:
        params["yield_speed"] = yield_speed
    data = {"name": "wall", "params": params,
            "sim": {"dt": 0.01, "control_period": 0.05, "duration": 90.0, "seed": 1,
                    "goal_tolerance": 0.1},
            "agents": agents}
    return simulate(parse_scenario(data, "wall")).summary


@pytest.mark.slow
def test_a_wall_of_parked_agents_lets_a_jammed_one_through():
    paper = _wall(0.0)
    assert paper["converged"] == 5  # the crossing agent never gets through
    ours = _wall(None)
    assert ours["converged"] == 6
    assert ours["collisions"] == 0 and ours["violations"] == 0
    assert ours["min_distance"]["AA"] > P.d_m


def test_the_agent_process_reads_and_sends_the_jam_flag():
    from agent.process import Agent
    from protocol import wire
    from protocol.scenario import load_scenario

    agent = Agent(load_scenario("circle"), "a01")
    for seq, jam in ((1, True), (2, False), (3, True)):
        st = wire.State("a02", 7, seq, agent.now, 1.0, 0.0, math.pi, 0.0, 0.0, False, False,
                        False, jam)
        agent.on_rx(wire.rx_key(agent.fleet, "a01", 0, 0, "a02"), wire.encode(st))
        assert agent.heard["a02"].jam is jam
    # jammed in a conflict with a02 (no progress since it began): the State says so
    x, y = agent.goal.x + 3.0, agent.goal.y
    agent.memory.in_conflict, agent.memory.jammed, agent.memory.best = True, True, 0.0
    obs = wire.Observation(0.0, 0, x, y, 0.0, (wire.Body("a02", x + 1.0, y, math.pi, 0.0, False),))
    state, _ctrl = agent.step(obs, late=False)
    assert state.jam is True
    assert wire.decode(wire.encode(state), wire.State).jam is True


def test_the_agent_process_reads_and_sends_b_silent():
    from agent.process import Agent
    from protocol import wire
    from protocol.scenario import load_scenario

    agent = Agent(load_scenario("circle"), "a01")
    for seq, bs in ((1, True), (2, False)):
        st = wire.State("a02", 7, seq, agent.now, 1.0, 0.0, math.pi, 0.0, 0.0, True, False,
                        False, False, bs)
        agent.on_rx(wire.rx_key(agent.fleet, "a01", 0, 0, "a02"), wire.encode(st))
        assert agent.heard["a02"].b_silent is bs
    # a03 is sensed but never heard: past stale_timeout it is a silent class-A, so our
    # b comes from it alone; a true class-B in view as well, and it does not
    x, y = agent.goal.x + 3.0, agent.goal.y
    mute = wire.Body("a03", x, y + 1.0, 0.0, 0.0, False)
    real = wire.Body("b01", x - 1.0, y, 0.0, 0.2, True)
    agent.memory.seen = {"a03": -10.0}
    for late in (False, True):  # (braking on a missed deadline says the same)
        for bodies, b_silent in (((mute,), True), ((mute, real), False)):
            agent.memory.seen = {"a03": -10.0}
            state, _ = agent.step(wire.Observation(0.0, 0, x, y, 0.0, bodies), late=late)
            assert (state.b, state.b_silent) == (True, b_silent), (late, bodies)
            assert wire.decode(wire.encode(state), wire.State).b_silent is b_silent


def test_the_agent_process_marks_a_message_sent_before_its_last_observation_late():
    from agent.process import Agent
    from protocol import wire
    from protocol.scenario import load_scenario

    agent = Agent(load_scenario("circle"), "a01")
    agent.now = 5.0  # the last observation's time (world clock)
    for seq, sent, late in ((1, 4.8, True), (2, 5.0, False)):
        st = wire.State("a02", 7, seq, sent, 1.0, 0.0, math.pi, 0.0, 0.0, False, False)
        agent.on_rx(wire.rx_key(agent.fleet, "a01", 0, 0, "a02"), wire.encode(st))
        assert agent.heard["a02"].t == sent and agent.heard["a02"].late is late


MID = {"delay": 0.2, "jitter": 0.05, "loss": 0.3}


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "n", "size", "gap", "channel"), [
    # without stepping aside (yield_speed = 0) 17, 19, 19 and 28 arrived
    (1000, 20, 10.0, 1.3, None),
    (1004, 20, 10.0, 1.3, None),
    (1002, 20, 10.0, 1.3, MID),
    (1000, 30, 12.0, 1.6, None),
    # stepping aside at 0.25 m/s (the default before 0.5): 12 and 26 of 30 arrived
    (1037, 30, 10.0, 1.3, None),
    (1007, 30, 10.0, 1.3, None),
])
def test_dense_crossings_arrive_with_parked_agents_making_way(seed, n, size, gap, channel):
    from tests.support.gen import dense_crossing

    s = simulate(dense_crossing(seed, n=n, size=size, goal_gap=gap, channel=channel)).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == n


# ---------------------------------------------------------------- homing


def test_near_a_clear_goal_the_agent_steers_by_its_goal_term_alone():
    from protocol.decision import field_and_rate

    goal = Goal.make(0.0, 0.0, 0.0)
    # 0.1 m short of the goal; a parked neighbour 0.88 m beyond it, within d_r of us
    k = nb(0.88, 0.0, nid="k")
    x = -0.1
    blended = field_and_rate(x, 0.0, 0.1, 0.0, goal, [k], P)
    assert blended[0] < 0.0  # the paper's field (19): the goal term is off, pushed back
    d = step([k], Memory(0.05, "i"), x=x, goal=goal)
    alone = field_and_rate(x, 0.0, d.u, 0.0, goal, (), P)
    assert d.phi == pytest.approx(alone[2]) and math.cos(d.phi) > 0.99
    # the speed law still holds it: moving towards a standing k inside d_ε it may
    # not close faster than its bound allows
    assert 0.0 <= d.u <= P.k_u * math.tanh(0.1) + 1e-12


def test_homing_not_onto_an_occupied_goal_nor_far_from_it_nor_near_a_class_b():
    from protocol.decision import field_and_rate

    goal = Goal.make(0.0, 0.0, 0.0)
    sit = nb(P.d_m - 0.01, 0.0, nid="k")  # nearer the goal than d_m: occupied
    d = step([sit], Memory(0.05, "i"), x=-0.2, goal=goal)
    assert d.phi == pytest.approx(field_and_rate(-0.2, 0.0, d.u, 0.0, goal, [sit], P)[2])
    # within d_m + 5 cm, one that moves or is jammed holds the goal too: it is not
    # parked there, and it may need the room; so does a silent body (a dead robot's
    # d_m ring is gone round, not pressed against)
    dead = Neighbour("k", P.d_m + 0.04, 0.0, math.pi, 0.0, 0.0, True, False, False, 0.0,
                     0.0, False, True)
    # (the jammed one heads away from us: ahead of it we would step off its line of
    # travel, test_a_parked_agent_steps_aside_for_a_jammed_neighbour)
    jammed = nb(P.d_m + 0.04, 0.0, jam=True, nid="k", theta=0.0)
    for k in (nb(P.d_m + 0.04, 0.0, nid="k", u=0.3), jammed, dead):
        d = step([k], Memory(0.05, "i"), x=-0.2, goal=goal)
        assert d.phi == pytest.approx(field_and_rate(-0.2, 0.0, d.u, 0.0, goal, [k], P)[2])
    k = nb(0.9, 0.0, nid="k")
    far = step([k], Memory(0.05, "i"), x=-0.35, goal=goal)  # beyond 0.3 m: the blend
    assert far.phi == pytest.approx(field_and_rate(-0.35, 0.0, far.u, 0.0, goal, [k], P)[2])
    b = Neighbour("o", -0.2, 1.1, 0.0, 0.3, 0.0, True, False, False, 0.3)
    with_b = step([k, b], Memory(0.05, "i"), x=-0.2, goal=goal)
    assert math.cos(with_b.phi) < 0.99  # the class-B's node still bends the field


def test_a_goal_just_beyond_d_m_of_a_parked_neighbour_is_homed_to():
    from protocol.decision import field_and_rate

    goal = Goal.make(0.0, 0.0, 0.0)
    # a neighbour standing 0.82 m from the goal (parked at its own, which the validator
    # allows), not jammed: the goal is free
    k = nb(P.d_m + 0.02, 0.0, nid="k")
    d = step([k], Memory(0.05, "i"), x=-0.2, goal=goal)
    assert d.phi == pytest.approx(field_and_rate(-0.2, 0.0, d.u, 0.0, goal, (), P)[2])
    assert math.cos(d.phi) > 0.99 and d.u > 0.0


def test_an_agent_pushed_off_its_goal_homes_from_d_r():
    """Once home, an agent pushed off (stepping aside for a jammed neighbour, say) homes
    from up to d_r (1 m here) when the goal is clear: between two neighbours parked 0.9 m from its
    goal the blend (19) points it away, and it stood 0.35-0.7 m off, jammed, until one
    of them stepped aside for it and was kept off in turn (bench.scan ring 9458: 15 of
    19 home at 150 s; tight 9448: 23 of 24)."""
    from protocol.decision import field_and_rate

    goal = Goal.make(0.0, 0.0, 0.0)
    ks = [nb(0.0, 0.9, nid="k1"), nb(0.0, -0.9, nid="k2")]  # parked 0.9 m off the goal
    x = -0.6
    blend = field_and_rate(x, 0.0, 0.27, 0.0, goal, ks, P)[2]
    assert math.cos(blend) < -0.99  # the paper's field: straight away from the goal
    fresh = step(ks, Memory(0.05, "i"), x=x, goal=goal)  # never home yet: the field
    assert fresh.phi == pytest.approx(field_and_rate(x, 0.0, fresh.u, 0.0, goal, ks, P)[2])
    m = parked("i")
    d = step(ks, m, x=x, goal=goal)  # 0.6 m off: pushed off
    assert not m.arrived and m.returning
    assert d.phi == pytest.approx(field_and_rate(x, 0.0, d.u, 0.0, goal, (), P)[2])
    assert math.cos(d.phi) > 0.99 and d.u > 0.0  # the speed law still applies
    # farther than d_r, or with a class-B in range, or with the goal taken: the field
    far = step(ks, m, x=-1.05, goal=goal)
    assert far.phi == pytest.approx(field_and_rate(-1.05, 0.0, far.u, 0.0, goal, ks, P)[2])
    b = Neighbour("o", -0.6, 1.15, 0.0, 0.3, 0.0, True, False, False, 0.3)
    with_b = step([*ks, b], m, x=x, goal=goal)
    assert math.cos(with_b.phi) < 0.99
    taken = [*ks, nb(0.5, 0.0, nid="k3")]
    d = step(taken, m, x=x, goal=goal)
    assert d.phi == pytest.approx(field_and_rate(x, 0.0, d.u, 0.0, goal, taken, P)[2])
    # among obstacles the plan (17) owns the approach: homing keeps its 0.3 m there
    from protocol.fields import ObstacleGeom

    obs = (ObstacleGeom.make(-3.0, 3.0, 0.3, 0.5, P.rho, P.rho_eps, goal.x, goal.y),)
    among = decide(x, 0.0, 0.0, goal, ks, P, R, m, obs)
    assert m.returning and math.cos(among.phi) < 0.0  # the field: away from the goal
    # home again: the next push starts from the same rule, nothing left over
    step(ks, m, x=0.0, goal=goal)
    assert m.arrived and not m.returning


@pytest.mark.slow
def test_a_parked_agent_steps_off_a_jammed_neighbour_s_way_not_along_it():
    """bench.scan swap 9608: each goal of a row approached along the row, through the
    agent parked at the one before it. Stepping aside straight away from the jammed
    a04 pushed a05 ahead of it into a04's own goal, between parked agents, in a 100 s
    cycle (13 of 18 home at 200 s)."""
    from bench import scan

    res = scan.run_one(("swap", 9608, "ideal"))
    assert res["A"] == 18 and res["collisions"] == 0 and res["violations"] == 0
    assert res["converged"] == 18


@pytest.mark.slow
@pytest.mark.parametrize("family, seed, n", [("ring", 9458, 19), ("tight", 9448, 24)])
def test_goals_packed_0_9_m_apart_are_all_reached(family, seed, n):
    from bench import scan

    # ring 9458: goals 0.89-1.08 m apart in a chain of six; tight 9448: four goals
    # 0.96-1.0 m apart. Parked agents stepped aside for jammed ones and could not
    # come back through the field between the others (15 of 19, 23 of 24 home).
    res = scan.run_one((family, seed, "ideal"))
    assert res["A"] == n and res["collisions"] == 0 and res["violations"] == 0
    assert res["converged"] == n


def _pair(gap: float, later: float, channel: dict | None = None) -> dict:
    """Two class-A whose goals are ``gap`` m apart, the second ``later`` m farther out."""
    link = "".join(f"{k} = {v}\n" for k, v in (channel or {}).items())
    text = f"""
name = "pair"
[params]
rho = 0.4
[sim]
duration = 80.0
[[agents]]
id = "a00"
class = "A"
start = [-3.0, 1.0, 0.0]
goal = [0.0, 0.0]
[[agents]]
id = "a01"
class = "A"
start = [{gap + 3.0 + later}, -1.0, 3.14]
goal = [{gap}, 0.0]
[channel]
{link}"""
    return simulate(parse_scenario(tomllib.loads(text), "pair")).summary


@pytest.mark.parametrize("gap", [0.81, 0.82])
@pytest.mark.parametrize("later", [0.0, 5.0])
def test_two_goals_just_beyond_d_m_apart_are_both_reached(gap, later):
    # With homing blocked by any neighbour within d_m + 5 cm of the goal, parked ones
    # too, the first one home was pushed off by the second and never came back
    # (later = 5: 1 of 2 home), or neither got there (gap 0.81, arriving together).
    s = _pair(gap, later)
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 2


@pytest.mark.parametrize("gap", [0.82, 0.86])
@pytest.mark.parametrize("later", [0.0, 5.0])
def test_two_goals_just_beyond_d_m_apart_are_both_reached_under_delay(gap, later):
    # 0.2 s / 30 %: hedged for the whole delay, the parked one looked u_max × 0.25 s ×
    # comm_inflation nearer than it was, and the other stopped short for good (3 of
    # these 4 before a standing neighbour on a live stream was hedged for one period).
    s = _pair(gap, later, MID)
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 2


@pytest.mark.slow
def test_a_tight_circle_swap_with_goals_0_82_m_apart_all_arrive():
    from bench import scan

    # 28 agents 1.2 m apart on the circle; the goals of a00 and a27 are 0.82 m apart.
    # They took turns at their goals for good (each pushed off by the other's arrival,
    # then stepping aside for it once jammed): 27 of 28 in 400 s.
    res = scan.run_one(("ring", 3, "ideal"))
    assert res["A"] == 28 and res["collisions"] == 0 and res["violations"] == 0
    assert res["converged"] == 28


@pytest.mark.slow
def test_a_dense_circle_swap_on_a_bursty_channel_swirls():
    from bench import scan

    # 22 agents 1.2 m apart on a 4.8 m circle, 0.3 s / 50 % loss with bursts. Messages
    # lost in bursts make live neighbours silent, every neighbour of theirs said b, and
    # µ held the swirl off for nearly everyone: none home until 150 s (2 of 22 at the
    # end of this run). b_silent tells a silent class-A from a class-B: home at 100 s.
    res = scan.run_one(("ring", 27, "bad"))
    assert res["A"] == 22 and res["collisions"] == 0 and res["violations"] == 0
    assert res["converged"] == 22


@pytest.mark.slow
def test_goals_nearer_than_d_r_are_reached():
    from tests.support.gen import dense_crossing

    # goals only 0.9 m apart (d_m < 0.9 < d_r): with the paper's field 17 of 20 arrive
    s = simulate(dense_crossing(1001, n=20, size=10.0, goal_gap=0.9)).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 20


def busy(x, y, theta, u, b=True, nid="k", b_silent=False):
    """A class-A neighbour that says it has a class-B near (b)."""
    return Neighbour(nid, x, y, theta, u, 0.0, False, b, False, P.u_max, 0.0, False, False, False,
                     b_silent)


def test_a_parked_agent_makes_way_for_a_neighbour_fleeing_a_class_b():
    # k, 1.0 m east and busy with a class-B, backs towards the parked agent at 0.4 m/s
    # (random 24A+6B crowd 168: it had nowhere else to go)
    m = parked()
    d = step([busy(1.0, 0.0, 0.0, -0.4)], m, theta=math.pi)
    assert m.n_yield == 1 and m.yield_t > 0.0
    assert d.u == pytest.approx(P.yield_speed)  # forwards: west, away from k
    assert not d.jam  # making way does not ask others to make way
    # it holds for _YIELD_HOLD after k stops closing in, standing still meanwhile
    d = step([busy(1.0, 0.0, 0.0, 0.0)], m, theta=math.pi)
    assert m.yield_t > 0.0 and d.u == 0.0

    # within _YIELD_NEAR of its goal counts as parked; facing k, it turns first, standing
    m = Memory(0.05, "p")
    d = step([busy(0.8, 0.0, 0.0, -0.4)], m, x=-0.2, theta=0.0)
    assert m.n_yield == 1 and d.u == 0.0 and d.omega != 0.0

    cases = {
        "k not busy": ([busy(1.0, 0.0, 0.0, -0.4, b=False)], HOME, parked()),
        # a silent class-A (a dead robot, say) in view: its b would be set too, and two
        # parked agents beside one made way for each other in turn, for ever
        "a silent body in view": ([busy(1.0, 0.0, 0.0, -0.4),
                                   Neighbour("s0", 0.0, 1.2, 0.0, 0.0, 0.0, True, False, False,
                                             0.0, 0.0, True, True, False)], HOME, parked()),
        # k's b comes from silent class-A alone (b_silent): no class-B is closing on it.
        # On a bursty channel each of two parked neighbours, missing the other's
        # messages, took it for silent and said b: they made way for each other in
        # turn (bench.scan ring 7013, 0.3 s / 50 % + bursts: 20 of 30 home)
        "k busy with a silent body": ([busy(1.0, 0.0, 0.0, -0.4, b_silent=True)], HOME,
                                      parked()),
        "k moving off": ([busy(1.0, 0.0, 0.0, 0.4)], HOME, parked()),
        "k beyond d_c": ([busy(1.3, 0.0, 0.0, -0.4)], HOME, parked()),
        "not parked": ([busy(1.0, 0.0, 0.0, -0.4)], FAR, Memory(0.05, "p")),
        # a class-B in its own view: that crowd has no room to spare
        "a class-B in view": ([busy(1.0, 0.0, 0.0, -0.4),
                               Neighbour("b0", 0.0, 1.2, 0.0, 0.0, 0.0, True, False, False,
                                         0.2, 0.0, True, False, False)], HOME, parked()),
    }
    for name, (nbrs, goal, mem) in cases.items():
        step(nbrs, mem, theta=math.pi, goal=goal)
        assert mem.n_yield == 0 and mem.yield_t == 0.0, name
    # yield_speed = 0 keeps the paper's parked agents
    m = parked()
    d = step([busy(1.0, 0.0, 0.0, -0.4)], m, theta=math.pi, params=Params(jam_time=1.0,
                                                                        yield_speed=0.0))
    assert m.n_yield == 0 and d.u == 0.0


@pytest.mark.slow
def test_a_random_class_b_crowd_where_a_parked_agent_walled_in_a_fleeing_one():
    """Random 24 A + 6 B crowd 168: a16, between two class-B converging on it, backed
    towards a02, parked at its goal, which stood still; b04 hit a16. Parked agents now
    make way for a neighbour busy with a class-B that closes in on them."""
    s = simulate(random_crossing(168, n=24, n_b=6)).summary
    assert (s["collisions"], s["violations"]) == (0, 0), s["violation_pairs"]
    assert s["rules"]["step_aside"] > 0


@pytest.mark.slow
def test_a_knot_of_agents_on_each_other_s_goals_unties():
    """bench.scan tight 9633, ideal channel: a13 pushed onto a21's goal and crawling at
    the 0.025 m/s u_iε it had re-entered the conflict with, a21 beside a13's, and later
    a21 stepping aside at u = 0 for a jammed a17, pressed between it and two parked
    agents; 18 of 24 home at 250 s. With the returning u_iε not below u_c, 22; with a
    pinned stepping aside given up as well, 24."""
    from bench import scan

    res = scan.run_one(("tight", 9633, "ideal"))
    assert res["violations"] == 0
    assert res["converged"] == res["A"]

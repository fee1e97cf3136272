"""The contingency plan (protocol.contingency) and the robot's watchdog that plays
it (world.core.late_command): what a robot does while its controls are late."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.contingency import MAX_PLAN, advance, contingency, needs_plan, plan_steps
from protocol.decision import Goal, Memory, Neighbour, decide
from protocol.fields import AgentBump
from protocol.params import Params, Robust
from protocol.scenario import load_scenario
from tests.support.scenarios import chased
from world.core import BRAKED, HELD, HOLD, PLANNED, hold_periods, late_command
from world.kinematics import unicycle_step
from world.sim import simulate

P, R = Params(), Robust()
BUMP = AgentBump(P.d_r, P.d_c)
T = 0.05  # s, control period


def test_plan_steps():
    assert plan_steps(1.0, 0.05) == 20
    assert plan_steps(R.plan_horizon, 0.05) == 20  # the default: one second
    assert plan_steps(0.0, 0.05) == 0
    assert plan_steps(0.01, 0.05) == 1  # a horizon shorter than a period is one period
    assert plan_steps(1e6, 0.05) == MAX_PLAN


@pytest.mark.parametrize(("u", "omega"), [(0.5, 0.0), (0.5, 1.3), (-0.3, -2.0), (0.0, 4.0),
                                          (1.0, 1e-12)])
def test_advance_is_the_worlds_kinematics(u, omega):
    """The rollout predicts the agent as the world moves it: one period's arc equals
    the world's dt steps of it."""
    pose = np.array([[0.3, -1.2, 2.9]])
    ctl = np.array([[u, omega]])
    for _ in range(10):
        pose = unicycle_step(pose, ctl, T / 10)
    x, y, th = advance(0.3, -1.2, 2.9, u, omega, T)
    assert (x, y) == pytest.approx((pose[0, 0], pose[0, 1]), abs=1e-12)
    assert math.remainder(th - pose[0, 2], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_memory_copy_is_independent():
    mem = Memory(T, "a01")
    g = Goal.make(3.0, 0.0, 0.0)
    nb = [Neighbour("b01", 0.0, 1.0, -math.pi / 2, 0.3, 0.0, True, False, False, 0.3),
          Neighbour("a02", 1.0, 0.0, math.pi, 0.3, 0.05, False, True, False, 1.0, 0.025)]
    for _ in range(5):
        decide(0.0, 0.0, 0.0, g, nb, P, R, mem, (), BUMP)
    cp = mem.copy()
    for name in Memory.__slots__:
        assert getattr(cp, name) == getattr(mem, name), name
        if isinstance(getattr(mem, name), (dict, set)):
            assert getattr(cp, name) is not getattr(mem, name), name
    assert mem.tracks and mem.vel  # the containers that matter were filled
    cp.tracks.clear()
    cp.vel["x"] = (0.0, 0.0)
    cp.band.add("zz")
    assert mem.tracks and "x" not in mem.vel and "zz" not in mem.band


def _state(mem: Memory) -> dict:
    return {n: getattr(mem, n) for n in Memory.__slots__}


def _play(x, y, th, cmds, bodies, t0=0.0):
    """Drive (x, y, θ) through ``cmds`` (one per period) with each body straight
    on from where it is; the smallest distance to any of them on the way."""
    m = math.inf
    for k, (u, w) in enumerate(cmds, start=1):
        x, y, th = advance(x, y, th, u, w, T)
        for n in bodies:
            s = n.u * (t0 + k * T)
            m = min(m, math.hypot(x - n.x - s * math.cos(n.theta), y - n.y - s * math.sin(n.theta)))
    return m


def test_the_plan_is_decide_rolled_forward_and_leaves_the_memory_alone():
    """The plan is exactly what decide gives along the path it drives, with the class-B
    in view driving straight on, and the agent's own memory is not touched."""
    mem = Memory(T, "a01")
    g = Goal.make(4.0, 1.0, 0.3)
    b = Neighbour("b01", -1.0, 0.6, 0.4, 0.3, 0.0, True, False, False, 0.3)
    d = decide(0.0, 0.0, 0.0, g, [b], P, R, mem, (), BUMP)
    before = _state(mem)
    plan = contingency(0.0, 0.0, 0.0, g, [b], P, R, mem, d.u, d.omega, 20, (), BUMP)
    assert _state(mem) == before
    assert len(plan) == 40 and all(type(v) is float for v in plan)
    ref = mem.copy()
    x, y, th, u, w = 0.0, 0.0, 0.0, d.u, d.omega
    for k in range(20):
        x, y, th = advance(x, y, th, u, w, T)
        b = b._replace(x=b.x + 0.3 * T * math.cos(0.4), y=b.y + 0.3 * T * math.sin(0.4),
                       age=b.age + T)
        e = decide(x, y, th, g, [b], P, R, ref, (), BUMP)
        u, w = e.u, e.omega
        assert (plan[2 * k], plan[2 * k + 1]) == pytest.approx((u, w), abs=1e-12)
    # and it is deterministic
    b0 = Neighbour("b01", -1.0, 0.6, 0.4, 0.3, 0.0, True, False, False, 0.3)
    assert contingency(0.0, 0.0, 0.0, g, [b0], P, R, mem, d.u, d.omega, 20, (), BUMP) == plan
    assert contingency(0.0, 0.0, 0.0, g, [b0], P, R, mem, d.u, d.omega, 0, (), BUMP) == ()
    with pytest.raises(ValueError, match="MAX_PLAN"):
        contingency(0.0, 0.0, 0.0, g, [b0], P, R, mem, d.u, d.omega, MAX_PLAN + 1, (), BUMP)


def test_no_plan_without_a_class_b_in_view():
    """Against class-A neighbours braking is safe (they avoid a standing robot) and a
    plan played blind among them is not: none is sent. A silent class-A, treated as
    class-B, does not call for one either."""
    mem = Memory(T, "a01")
    g = Goal.make(4.0, 1.0, 0.3)
    a = Neighbour("a02", 1.0, 0.5, math.pi, 0.3, 0.05, False, False, False, P.u_max, 0.025)
    dead = Neighbour("a03", -1.0, 0.5, 0.0, 0.0, 0.6, True, False, False, 0.0, silent=True)
    b = Neighbour("b01", 0.0, -1.1, 0.0, 0.2, 0.0, True, False, False, 0.2)
    for nbrs, planned in (((), False), ((a,), False), ((a, dead), False), ((a, b), True),
                          ((dead, b), True)):
        assert needs_plan(nbrs) is planned
        d = decide(0.0, 0.0, 0.0, g, nbrs, P, R, mem.copy(), (), BUMP)
        plan = contingency(0.0, 0.0, 0.0, g, nbrs, P, R, mem, d.u, d.omega, 20, (), BUMP)
        assert len(plan) == (40 if planned else 0), nbrs


@pytest.mark.parametrize(("b_speed", "gap"), [(0.35, 1.0), (0.4, 1.1), (0.3, 0.95)])
def test_a_plan_outruns_a_class_b_from_behind_that_a_braked_robot_does_not(b_speed, gap):
    """The failure the plan exists for (docs/multihost.md): a class-B comes up behind
    an agent whose controls stall. Braked, the robot stands and the class-B drives
    into it; playing its plan, it keeps going and stays at least d_m away."""
    mem = Memory(T, "a01")
    g = Goal.make(8.0, 0.0, 0.0)
    b = Neighbour("b01", -gap, 0.0, 0.0, b_speed, 0.0, True, False, False, b_speed)
    x = y = th = 0.0
    for _ in range(10):  # under way, the class-B closing behind
        d = decide(x, y, th, g, [b], P, R, mem, (), BUMP)
        x, y, th = advance(x, y, th, d.u, d.omega, T)
        b = b._replace(x=b.x + b_speed * T)
    d = decide(x, y, th, g, [b], P, R, mem, (), BUMP)
    plan = contingency(x, y, th, g, [b], P, R, mem, d.u, d.omega, 20, (), BUMP)
    first = [(d.u, d.omega)]
    played = _play(x, y, th, first + list(zip(plan[::2], plan[1::2], strict=True)), [b])
    braked = _play(x, y, th, first + [(0.0, 0.0)] * 20, [b])
    assert braked < P.d_m < played


def test_a_class_a_neighbours_margin_grows_along_the_rollout():
    """Predicted at constant velocity, a class-A neighbour may react in ways we do not
    know, and may be as blind as we are: each period of prediction shrinks its
    distance by its whole ubound × the period more, so the plan slows for it where a
    constant-velocity prediction alone would not."""
    g = Goal.make(6.0, 0.0, 0.0)
    a = Neighbour("a02", 1.4, 0.0, math.pi, 0.0, 0.05, False, False, False, P.u_max, 0.0)
    far = Neighbour("b09", -3.0, 0.0, math.pi, 0.2, 0.0, True, False, False, 0.2)  # a plan's cause
    mem = Memory(T, "a01")
    d = decide(0.0, 0.0, 0.0, g, [a, far], P, R, mem, (), BUMP)
    args = (0.0, 0.0, 0.0, g, [a, far], P, R, mem, d.u, d.omega, 20, (), BUMP)
    grown = contingency(*args)
    half = contingency(*args, share=0.5)
    flat = contingency(*args, share=0.0)
    assert sum(flat[::2]) == pytest.approx(20 * d.u, rel=1e-3)  # unhindered
    assert sum(grown[::2]) < sum(half[::2]) < 0.8 * sum(flat[::2])
    # and it is the class-A neighbour's: a class-B at the same place is predicted as is
    b = a._replace(is_b=True, ubound=0.3)
    args = (0.0, 0.0, 0.0, g, [b, far], P, R, mem, d.u, d.omega, 20, (), BUMP)
    assert contingency(*args) == contingency(*args, share=0.0)


# ------------------------------------------------------------------ the robot's watchdog


def test_hold_periods():
    assert HOLD == 0.2
    assert hold_periods(0.05) == 4
    assert hold_periods(0.5) == 1


def test_late_command_plays_the_plan_then_brakes():
    plan = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)  # three periods
    assert late_command(0.9, 0.8, plan, 1, 4) == (0.1, 0.2, PLANNED)
    assert late_command(0.9, 0.8, plan, 3, 4) == (0.5, 0.6, PLANNED)
    # a plan shorter than the hold: its last command is held to the hold's end
    assert late_command(0.9, 0.8, plan, 4, 4) == (0.5, 0.6, HELD)
    assert late_command(0.9, 0.8, plan, 5, 4) == (0.0, 0.0, BRAKED)
    long = tuple(float(v) for v in range(40))
    assert late_command(0.9, 0.8, long, 20, 4) == (38.0, 39.0, PLANNED)
    assert late_command(0.9, 0.8, long, 21, 4) == (0.0, 0.0, BRAKED)


def test_late_command_without_a_plan_holds_then_brakes():
    assert late_command(0.9, 0.8, (), 1, 4) == (0.9, 0.8, HELD)
    assert late_command(0.9, 0.8, (), 4, 4) == (0.9, 0.8, HELD)
    assert late_command(0.9, 0.8, (), 5, 4) == (0.0, 0.0, BRAKED)
    assert late_command(0.9, 0.8, (), 0, 4) == (0.0, 0.0, BRAKED)  # not late: not its job


# ------------------------------------------------------------------ who sends and plays it


def test_the_agent_process_sends_its_plan_with_each_control():
    from agent.process import Agent
    from protocol import wire
    from protocol.scenario import load_scenario

    # a class-B in view, 1.1 m behind, driving away: it calls for a plan
    def seen(t):
        return (wire.Body("b01", -4.1 - 0.2 * t, 0.0, math.pi, 0.2, True),)
    obs = wire.Observation(0.0, 0, -3.0, 0.0, 0.0, seen(0.0), 0)
    ctrl = Agent(load_scenario("circle"), "a01").step(obs, late=False)[1]
    assert len(ctrl.plan) == 2 * plan_steps(R.plan_horizon, 0.05) == 40
    assert wire.decode(wire.encode(ctrl), wire.Control).plan == ctrl.plan
    # its first command is decide's next one, from the pose (u, ω) leads to
    agent = Agent(load_scenario("circle"), "a01")
    agent.step(obs, late=False)
    x, y, th = advance(-3.0, 0.0, 0.0, ctrl.u, ctrl.omega, 0.05)
    nxt = agent.step(wire.Observation(0.05, 1, x, y, th, seen(0.05), 0), late=False)[1]
    assert (nxt.u, nxt.omega) == pytest.approx(ctrl.plan[:2], abs=1e-12)
    # nobody in view: no plan
    alone = wire.Observation(0.0, 0, -3.0, 0.0, 0.0, (), 0)
    assert Agent(load_scenario("circle"), "a01").step(alone, late=False)[1].plan == ()
    off = Agent(load_scenario("circle", ["robust.plan_horizon=0"]), "a01")
    assert off.step(obs, late=False)[1].plan == ()
    # running behind, the agent sends no plan (the world holds its command instead)
    assert Agent(load_scenario("circle"), "a01").step(obs, late=False, plan=False)[1].plan == ()
    # an answer that is late brakes (brake_on_miss) where only class-A are about ...
    late_alone = Agent(load_scenario("circle"), "a01").step(alone, late=True)[1]
    assert (late_alone.u, late_alone.omega, late_alone.plan) == (0.0, 0.0, ())
    # ... but not in a class-B's view: it decides and plans, behind or not (a braked
    # robot would stand in its path while the world held the stop)
    late_b = Agent(load_scenario("circle"), "a01").step(obs, late=True, plan=False)[1]
    assert (late_b.u, late_b.omega) == (ctrl.u, ctrl.omega) and late_b.plan == ctrl.plan
    assert late_b.misses == 1


def test_the_world_plays_a_late_agents_plan_then_brakes():
    from protocol import wire
    from protocol.scenario import load_scenario
    from world.process import WorldProcess

    w = WorldProcess(load_scenario("circle"))
    w.alive = set(w.a_ids)
    i = w.core.index["a01"]
    plan = tuple(float(v) for v in np.linspace(0.05, 1.0, 40) * np.tile([1.0, -0.5], 20))
    w.controls["a01"] = wire.Control("a01", 1, 9, 0.45, 0.3, 0.1, step=9, plan=plan)
    seen = []
    for k in range(10, 32):
        w._apply_controls(k)
        seen.append(tuple(w.core.controls[i]))
    assert seen[:20] == [plan[2 * j:2 * j + 2] for j in range(20)]
    assert seen[20:] == [(0.0, 0.0), (0.0, 0.0)]
    others = len(w.a_ids) - 1  # no control at all from them: braked every period
    summary = w._summary(1.0)
    assert summary["late_controls"] == {"planned": 20, "held": 0,
                                        "braked": 2 + 22 * others,
                                        "past_hold": 22 - 4, "longest": 22}
    # when: a01 braked from period 30 on (0.05 s periods), still at the last one; the
    # others from the first period applied
    period = w.period
    assert summary["brakes"]["a01"] == [[round(30 * period, 6), round(32 * period, 6)]]
    assert all(summary["brakes"][a] == [[round(10 * period, 6), round(32 * period, 6)]]
               for a in w.a_ids if a != "a01")
    # without a plan: held for 0.2 s, then braked
    w.controls["a01"] = wire.Control("a01", 1, 10, 0.5, 0.3, 0.1, step=40)
    for k, want in ((41, (0.3, 0.1)), (44, (0.3, 0.1)), (45, (0.0, 0.0))):
        w._apply_controls(k)
        assert tuple(w.core.controls[i]) == want
    # a control on time ends the span; held (not braked) 0.2 s, then a second one opens
    w.controls["a01"] = wire.Control("a01", 1, 11, 0.5, 0.3, 0.1, step=46)
    for k in (46, 48, 50, 51):
        w._apply_controls(k)
    spans = w._summary(1.0)["brakes"]["a01"]
    assert spans[1:] == [[round(45 * period, 6), round(46 * period, 6)],
                         [round(51 * period, 6), round(52 * period, 6)]]




def test_a_paused_process_s_robot_plays_its_plan_in_the_simulator_too(tmp_path):
    """zfleet sim models a paused process as the world process sees one: its robot
    plays the plan its last control carried (robust.plan_horizon), then stands.
    a01 drives east with class-B b01 catching up behind it: in view (1.2 m) at 3 s,
    not yet (1.3 m, beyond R_c) at 2 s, when there is no plan to play."""
    f = tmp_path / "chased.toml"
    f.write_text(chased())

    def left(horizon, at=3.0):
        return simulate(load_scenario(str(f), [
            f'faults=[{{at = {at}, kind = "pause", targets = ["a01"], duration = 10.0}}]',
            f"robust.plan_horizon={horizon}"])).summary["per_agent"]["a01"][
                "final_distance_to_goal"]

    none, half, one = left(0), left(0.5), left(1.0)
    # at about k_u tanh(distance) ≈ 0.5 m/s; without a plan it holds for HOLD (0.2 s)
    assert none - one == pytest.approx(0.5 * (1.0 - HOLD), abs=0.05)
    assert none - half == pytest.approx(0.5 * (0.5 - HOLD), abs=0.05)
    assert left(1.0, at=2.0) == left(0, at=2.0)

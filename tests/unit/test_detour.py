"""The detour (decide, docs/protocol.md §8): an agent stalled in a knot among obstacles
steers to a waypoint off to the right of its goal for a while, then tries its goal
again."""

from __future__ import annotations

import math

import pytest

from protocol.decision import (
    _DETOUR_LEN,
    _DETOUR_STALL,
    _DETOUR_TIME,
    Goal,
    Memory,
    Neighbour,
    _detour_point,
    decide,
)
from protocol.fields import AgentBump, ObstacleGeom
from protocol.params import Robust
from tests.support.gen import obstacle_crossing
from world.sim import _goal_obstacles

PERIOD = 0.05


def _knot():
    """Obstacle crossing 23 at t = 150 s, a05: jammed against an obstacle's touch circle
    beside a06, which steps aside for it against another obstacle. Its field points
    into the obstacle, the slide leaves nothing of it, and it stood there from 23 s on."""
    sc = obstacle_crossing(23)
    (spec,) = [a for a in sc.agents if a.id == "a05"]
    goal = Goal.make(*spec.goal)
    obs = _goal_obstacles(sc, goal)
    a06 = Neighbour("a06", -1.0473290150598533, -0.5851207881844465, 0.8660838631432507, 0.0,
                    PERIOD, False, False, False, sc.params.u_max, sc.params.u_max * PERIOD)
    pose = (-2.0695472733686633, -0.17928483108941107, 2.10936086092841)
    return sc.params, goal, obs, a06, pose


def _run(calls, pose, goal, nbrs, p, mem, obs):
    bump = AgentBump(p.d_r, p.d_c)
    return [decide(*pose, goal, nbrs, p, Robust(), mem, obs, bump) for _ in range(calls)]


def test_the_waypoint_lies_right_of_the_goal_then_left_and_clear_of_obstacles():
    goal = Goal.make(10.0, 0.0, 0.0)
    assert _detour_point(0.0, 0.0, goal, (), 2.0, 0)[:2] == pytest.approx((0.0, -2.0))
    # the next try turns the other way; its heading is the way there
    w = _detour_point(0.0, 0.0, goal, (), 2.0, 1)
    assert w[:2] == pytest.approx((0.0, 2.0)) and w.theta == pytest.approx(math.pi / 2)
    # an obstacle on the right whose blending zone (ϱ_Z 0.7 m, ϱ_F 1.0 m) holds the
    # waypoint (0.9 m from its centre, the way there clear of ϱ_Z): so left
    ob = ObstacleGeom.make(0.0, -2.9, 0.3, 0.3, 0.4, 0.0, 10.0, 0.0)
    assert 0.7 < math.dist((0.0, -2.0), (ob.ox, ob.oy)) < 1.0
    assert _detour_point(0.0, 0.0, goal, (ob,), 2.0, 0)[:2] == pytest.approx((0.0, 2.0))
    # one in the way to the waypoint (not at it) blocks it too
    ob = ObstacleGeom.make(0.0, -1.0, 0.1, 0.3, 0.4, 0.0, 10.0, 0.0)
    assert _detour_point(0.0, 0.0, goal, (ob,), 2.0, 0)[:2] == pytest.approx((0.0, 2.0))
    # boxed in at both lengths: none
    ring = [ObstacleGeom.make(1.5 * math.cos(a), 1.5 * math.sin(a), 0.5, 0.3, 0.4, 0.0, 10, 0)
            for a in (k * math.pi / 4 for k in range(8))]
    assert _detour_point(0.0, 0.0, goal, ring, 2.0, 0) is None


def test_an_agent_stalled_in_a_knot_among_obstacles_detours_and_then_tries_again():
    p, goal, obs, a06, pose = _knot()
    mem = Memory(PERIOD, "a05")
    n_stall = round(_DETOUR_STALL / PERIOD)
    before = _run(n_stall - 2, pose, goal, [a06], p, mem, obs)
    # the knot: once jammed (jam_time), it neither drives nor turns, and it says so
    # (a06 steps aside for it)
    k = round(p.jam_time / PERIOD) + 2
    assert all(abs(d.u) < 1e-9 and d.omega == 0.0 for d in before[k:]) and before[-1].jam
    assert mem.detour is None
    ds = _run(4, pose, goal, [a06], p, mem, obs)
    wp = mem.detour
    assert wp is not None and mem.detours == 1 and mem.n_detour >= 1
    assert math.dist(pose[:2], wp[:2]) == pytest.approx(_DETOUR_LEN * p.rho)
    for ob in obs:  # outside every blending zone
        assert math.dist(wp[:2], (ob.ox, ob.oy)) ** 2 >= ob.rho_f2
    # and it moves: it turns towards the waypoint
    assert ds[-1].omega != 0.0 and abs(wrap_to(ds[-1].phi, pose[2])) > 0.3
    # held for _DETOUR_TIME, then the goal again, with a fresh stall clock
    held = 0
    while mem.detour is wp:
        _run(1, pose, goal, [a06], p, mem, obs)
        held += 1
        assert held <= round(_DETOUR_TIME / PERIOD) + 2
    assert held >= round(_DETOUR_TIME / PERIOD) - 6
    assert mem.detour is None and mem.stuck < 1.0
    after = _run(round(p.jam_time / PERIOD) + 2, pose, goal, [a06], p, mem, obs)
    assert abs(after[-1].u) < 1e-9 and after[-1].omega == 0.0  # the knot's field again
    # another one, 40 s stuck later, reaches farther (here, where it has not moved, the
    # same way: of the turns only the one behind it is clear)
    _run(n_stall + 2, pose, goal, [a06], p, mem, obs)
    wp2 = mem.detour
    assert wp2 is not None and mem.detours == 2 and wp2.theta == wp.theta
    assert math.dist(pose[:2], wp2[:2]) == pytest.approx(1.5 * _DETOUR_LEN * p.rho)


def test_no_detour_without_obstacles_with_a_class_b_in_view_or_stepping_aside():
    p, goal, obs, a06, pose = _knot()
    n = round(_DETOUR_STALL / PERIOD) + 20
    mem = Memory(PERIOD, "a05")
    _run(n, pose, goal, [a06], p, mem, ())
    assert mem.stall > _DETOUR_STALL and mem.detour is None and mem.n_detour == 0
    b = Neighbour("b00", -2.0, 1.1, 0.0, 0.0, 0.0, True, False, False, 0.3)
    mem = Memory(PERIOD, "a05")
    _run(n, pose, goal, [a06, b], p, mem, obs)
    assert mem.detour is None and mem.n_detour == 0
    # near its goal (within _YIELD_NEAR), stepping aside for a jammed neighbour
    jam = a06._replace(jam=True)
    near = Goal.make(pose[0] + 0.2, pose[1], 0.0)
    mem = Memory(PERIOD, "a05")
    _run(n, pose, near, [jam], p, mem, obs)
    assert mem.n_yield > 0 and mem.n_detour == 0


def test_stepping_aside_in_turn_does_not_restart_the_detours_clock(monkeypatch):
    """Knots of agents that take turns stepping aside for each other restart the stall
    clock with every turn (obstacle crossings with 6 obstacles: 19 of 224 agents
    stuck, no detour begun); the detour's own clock only restarts with progress."""
    import protocol.decision as decision

    # held at one pose, stepping aside here would be given up as pinned after 10 s
    # (decide's _PIN_TIME); this is about the detour's clock, so it is not
    monkeypatch.setattr(decision, "_PIN_TIME", math.inf)
    p, goal, obs, a06, pose = _knot()
    mem = Memory(PERIOD, "a09")  # a larger id than a06's: the id rule has it step aside
    jammed = a06._replace(jam=True)
    _run(round(45.0 / PERIOD), pose, goal, [jammed], p, mem, obs)
    assert mem.n_yield > 650 and mem.stall < 1.0 and mem.stuck >= 44.9  # (from 10-12 s on)
    assert mem.detour is None and mem.n_detour == 0  # not while stepping aside
    k = 0
    while mem.detour is None:  # a06 no longer jammed: once the hold is over, at once
        _run(1, pose, goal, [a06], p, mem, obs)
        k += 1
        assert k * PERIOD <= 1.5
    assert mem.stall < 2.0 and mem.stuck > _DETOUR_STALL
    # progress restarts it; being parked clears it
    mem = Memory(PERIOD, "a05")
    _run(round(30.0 / PERIOD), pose, goal, [a06], p, mem, obs)
    psi = math.atan2(goal.y - pose[1], goal.x - pose[0])
    nearer = (pose[0] + 0.15 * math.cos(psi), pose[1] + 0.15 * math.sin(psi), pose[2])
    _run(1, nearer, goal, [a06], p, mem, obs)
    assert mem.stuck == 0.0
    mem.detours = 3  # and a new trip starts with the shortest detour again
    _run(round(30.0 / PERIOD), pose, Goal.make(pose[0] + 0.1, pose[1], 0.0), [a06], p, mem, obs)
    assert mem.stuck == 0.0 and mem.detours == 0


def test_a_detour_goes_on_out_of_everyones_range_and_ends_with_its_time():
    """A 2 m detour leaves the neighbours' R_c within a second or so. It goes on alone,
    to its time or its waypoint, and the next one needs another 40 s stuck (ending it
    there with the clock full had every return into range start the next one at once,
    each farther: six in 8 s, 2 to 6 m)."""
    p, goal, obs, a06, pose = _knot()
    mem = Memory(PERIOD, "a05")
    _run(round(_DETOUR_STALL / PERIOD) + 2, pose, goal, [a06], p, mem, obs)
    wp = mem.detour
    assert wp is not None
    with_goal = _run(1, pose, goal, [], p, Memory(PERIOD, "a05"), obs)[0]
    alone = _run(5, pose, goal, [], p, mem, obs)
    assert mem.detour is wp  # it goes on
    assert abs(wrap_to(alone[-1].phi, with_goal.phi)) > 0.3  # steering to the waypoint
    _run(3, pose, goal, [a06], p, mem, obs)  # back in range: the same detour, no new one
    assert mem.detour is wp and mem.detours == 1
    held = 9
    while mem.detour is not None:
        _run(1, pose, goal, [], p, mem, obs)
        held += 1
        assert held <= round(_DETOUR_TIME / PERIOD) + 2
    assert held >= round(_DETOUR_TIME / PERIOD) - 2  # to its time, alone
    assert mem.stuck == 0.0
    _run(20, pose, goal, [a06], p, mem, obs)
    assert mem.detour is None and mem.detours == 1
    # reaching the waypoint ends it too, alone or not
    for nbrs in ([], [a06]):
        mem = Memory(PERIOD, "a05")
        _run(round(_DETOUR_STALL / PERIOD) + 2, pose, goal, [a06], p, mem, obs)
        wp = mem.detour
        assert wp is not None
        _run(1, (wp.x + 0.1, wp.y, wp.theta), goal, nbrs, p, mem, obs)
        assert mem.detour is None and mem.stuck == 0.0


def wrap_to(a, b):
    return math.remainder(a - b, 2.0 * math.pi)

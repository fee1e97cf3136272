"""Class-B pincers: class-A agents caught where several class-B paths cross.

Class-B agents yield to no one. When two or three close in from different
sides, every heading the field (19) offers closes on one of them, the speed
bounds (25) contradict each other and the paper's law stalls the agent where
their paths meet. decide() then steers along the heading that opens the
distance to every closing threat fastest (_escape_heading). A moving agent gets
through; an agent parked where three paths meet does not always (strict xfails:
the known limitation of docs/reliability.md §3).
"""

from __future__ import annotations

import math
import tomllib

import pytest

from protocol.decision import Goal, Memory, Neighbour, decide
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


PARKED = pytest.mark.xfail(strict=True, reason="a parked agent caught where 2-3 class-B "
                           "paths meet stalls and is hit (docs/reliability.md §3)")


@pytest.mark.parametrize(("n_b", "speed", "parked"), [
    (2, 0.2, False), (2, 0.3, False), (3, 0.2, False), (3, 0.3, False), (2, 0.2, True),
    (2, 0.3, True), pytest.param(3, 0.2, True, marks=PARKED),
    pytest.param(3, 0.3, True, marks=PARKED)])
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
    is behind: the agent keeps facing them and backs off. Its bounds allow up to
    0.25 m/s forwards, and the nominal speed is forwards, which drove an agent into
    one of them while it turned (perturbed paper-20-classB variant 24)."""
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

"""The contingency plan an agent sends with each control: ``decide`` rolled
forward over the next few control periods, for the world to play while that
agent's controls are late.

Why: a control that misses its period's deadline used to be held for 0.2 s and
then the robot braked. Under loss a TCP retransmission stalls a control stream
for longer than that, and a braked robot that was backing away from a class-B
stood in its path (docs/multihost.md). A real robot keeps running its own
loop on its last information; this is that loop's continuation, computed where
the protocol lives, from exactly what the agent knew when it answered.

A plan is sent only while a class-B is in view (``needs_plan``): braking is safe
against class-A neighbours, which avoid a standing robot, and a plan played blind
among them is a risk without the need.

The rollout predicts the agent with its own commands (the unicycle, exact arcs)
and every neighbour at constant velocity along its heading. A class-A
neighbour's distance is shrunk further by its whole ``ubound`` (u_max) for each
period of prediction: it reacts to us in ways the prediction does not know, and
while our plan plays it may be as blind as we are, so it is given no share of the
pair (the stale-information rules give a late message's sender ``comm_inflation``,
a half; docs/reliability.md §1). ``decide`` runs on a copy of the agent's memory;
the agent's own memory is not touched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from protocol.decision import Goal, Memory, Neighbour, decide
from protocol.fields import AgentBump, ObstacleGeom
from protocol.params import Params, Robust
from protocol.wire import MAX_PLAN  # periods one plan may cover

__all__ = ["MAX_PLAN", "advance", "contingency", "needs_plan", "plan_steps"]


def plan_steps(horizon: float, period: float) -> int:
    """Periods of plan for ``robust.plan_horizon`` (s) at ``period`` (s), ≤ MAX_PLAN."""
    if not (horizon > 0.0 and period > 0.0):
        return 0
    return min(MAX_PLAN, max(1, round(horizon / period)))


def advance(x: float, y: float, theta: float, u: float, omega: float,
            t: float) -> tuple[float, float, float]:
    """The unicycle driven at (u m/s, ω rad/s) for t s from (x, y, θ): the exact arc,
    as the world integrates it (world.kinematics), heading wrapped to (−π, π]."""
    dth = omega * t
    half = 0.5 * dth
    mid = theta + half
    step = u * t if -1e-9 < dth < 1e-9 else u * t * (math.sin(half) / half)
    th1 = theta + dth
    return (x + step * math.cos(mid), y + step * math.sin(mid),
            math.atan2(math.sin(th1), math.cos(th1)))


def needs_plan(neighbours: Sequence[Neighbour]) -> bool:
    """Whether a plan is worth sending: a class-B (not a silent class-A) is in view.

    Braking is safe against class-A neighbours, which avoid a standing robot; against
    a class-B, which avoids no one, it is not. A plan played blind among class-A
    alone is the risk without the need: in bench.late (controls late in stalls, 20 %
    of periods) plans everywhere broke d_m between class-A in 2 of 7 swap rings
    (0.62 m), holding and braking in none, while against class-B plans did better
    (0.80 m against 0.67 m; docs/reliability.md §2)."""
    return any(n.is_b and not n.silent for n in neighbours)


def contingency(x: float, y: float, theta: float, goal: Goal,
                neighbours: Sequence[Neighbour], params: Params, robust: Robust,
                memory: Memory, u: float, omega: float, steps: int,
                obstacles: Sequence[ObstacleGeom] = (),
                bump: AgentBump | None = None, share: float = 1.0) -> tuple[float, ...]:
    """The commands for the ``steps`` control periods after the one (u, ω) answers,
    flat: (u₁, ω₁, u₂, ω₂, ...); none (``()``) unless a class-B is in view
    (``needs_plan``).

    ``x, y, theta`` and ``neighbours`` are what the decision of (u, ω) was made
    from, ``memory`` the agent's memory after it (copied, not changed). ``share``:
    of ``ubound`` per second of prediction, how much nearer a class-A neighbour is
    taken to be (1: all of it).
    """
    if steps > MAX_PLAN:
        raise ValueError(f"contingency: steps {steps} > MAX_PLAN {MAX_PLAN}")
    if steps <= 0 or not needs_plan(neighbours):
        return ()
    mem = memory.copy()
    dt = memory.period
    grow = share * dt if robust.inflate else 0.0
    nbrs = list(neighbours)
    out: list[float] = []
    for _ in range(steps):
        x, y, theta = advance(x, y, theta, u, omega, dt)
        moved = []
        for n in nbrs:
            s = n.u * dt
            infl = n.infl if n.is_b else n.infl + grow * n.ubound
            moved.append(n._replace(x=n.x + s * math.cos(n.theta), y=n.y + s * math.sin(n.theta),
                                    age=n.age + dt, infl=infl))
        nbrs = moved
        d = decide(x, y, theta, goal, nbrs, params, robust, mem, obstacles, bump)
        u, omega = d.u, d.omega
        out.append(u)
        out.append(omega)
    return tuple(out)

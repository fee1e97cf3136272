"""``zfleet sim``: the whole fleet in one process, deterministic for a seed.

Every class-A agent's control is computed by ``protocol.decision.decide`` (the
same function the agent process calls) from what that agent knows: sensing of
the bodies within R_c, and the last state it heard from each class-A agent,
delivered by the same link model the world process uses. All agents decide
from the same snapshot (Jacobi), controls are held for a control period
(zero-order hold) and the kinematics and safety record run at every dt.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from protocol.contingency import contingency, plan_steps
from protocol.decision import CASES, Goal, Heard, Memory, Sensed, build_neighbours, decide
from protocol.fields import AgentBump, ObstacleGeom
from protocol.scenario import Scenario
from world.channel import DelayLine, LinkConfig, LinkModel
from world.core import WorldCore, hold_periods, late_command
from world.faults import FaultClock, degraded_link
from world.summary import AgeStats

log = logging.getLogger(__name__)

Progress = Callable[[float, float, float, int, int], None]


@dataclass
class _Agent:
    """One simulated class-A agent: exactly what an agent process would hold."""

    idx: int
    id: str
    goal: Goal
    obstacles: tuple[ObstacleGeom, ...]
    memory: Memory = field(default_factory=Memory)
    heard: dict[str, Heard] = field(default_factory=dict)
    alive: bool = True  # its process runs (not killed, not paused)
    killed: bool = False
    incarnation: int = 0
    # what its last decision was made from and gave: (x, y, θ, neighbours, u, ω); a
    # paused process's robot plays the plan it would have sent with it
    last: tuple | None = None
    plan: tuple[float, ...] = ()
    lag: int = 0  # periods since its last command, while paused


@dataclass
class SimResult:
    summary: dict[str, Any]
    world: WorldCore


def _goal_obstacles(sc: Scenario, goal: Goal) -> tuple[ObstacleGeom, ...]:
    p = sc.params
    return tuple(ObstacleGeom.make(o.center[0], o.center[1], o.radius, o.blend, p.rho,
                                   p.rho_eps, goal.x, goal.y) for o in sc.obstacles)


def simulate(sc: Scenario, *, progress: Progress | None = None) -> SimResult:
    """Run the scenario to its duration and return its summary and final world."""
    wall0 = time.perf_counter()
    p = sc.params
    rb = sc.robust
    world = WorldCore(sc)
    cp = sc.sim.control_period
    n_sub = max(1, round(cp / sc.sim.dt))
    n_steps = max(1, round(sc.sim.duration / cp))
    link = LinkModel(LinkConfig.from_channel(sc.channel, p.R_c), sc.sim.seed)
    line = DelayLine()
    bump = AgentBump(p.d_r, p.d_c)
    hold = hold_periods(cp)
    ids = world.ids
    is_a = world.is_a.tolist()
    b_speed = world.b_speed
    agents: list[_Agent] = []
    for k in world.a_idx.tolist():
        spec = sc.agents[k]
        g = Goal.make(*spec.goal)
        agents.append(_Agent(k, spec.id, g, _goal_obstacles(sc, g),
                             Memory(sc.sim.control_period, spec.id)))
    by_id = {a.id: a for a in agents}
    slot = {a.idx: n for n, a in enumerate(agents)}  # body index -> agents[...]
    faults = FaultClock(sc.faults)
    ages = AgeStats()
    sent = 0
    rejected = 0
    steps_done = 0
    case_counts = [0] * len(CASES)
    last_report = wall0
    new = tuple.__new__

    for step in range(n_steps):
        t = step * cp
        for ev in faults.due(t):
            _apply_fault(ev, t, by_id, link, sc, bump)
            world.note_process_fault(ev.kind, ev.targets)
            faults.mark(ev, t)
        for rcv, snd, h in line.pop_due(t + 1e-9):
            ag = agents[rcv]
            if not ag.alive:
                continue
            old = ag.heard.get(snd)
            if old is not None and h.t <= old.t:
                rejected += 1  # reordered by jitter: the receiver's sequence filter drops it
                continue
            ag.heard[snd] = h

        nbrs_of = world.neighbours_of()
        poses = world.poses.tolist()
        speeds = world.controls[:, 0].tolist()
        # what the decisions produce, in agent order: the commands for set_controls,
        # and the messages of those with someone in range
        c_idx: list[int] = []
        c_u: list[float] = []
        c_w: list[float] = []
        talk = []
        for ag in agents:
            if not ag.alive:
                continue
            k = ag.idx
            x, y, th = poses[k]
            js = nbrs_of.get(k)
            if js:
                # Sensed(...) without NamedTuple's Python-level __new__
                sensed = [new(Sensed, (ids[j], *poses[j], speeds[j], not is_a[j], t)) for j in js]
                nbrs = build_neighbours(t, x, y, p, rb, ag.heard, sensed, b_speed, ag.id,
                                        ag.memory)
                for nb in nbrs:
                    if not nb.is_b:
                        ages.add(nb.age)
            else:
                nbrs = ()
                if ag.memory.seen:
                    ag.memory.seen = {}
            dec = decide(x, y, th, ag.goal, nbrs, p, rb, ag.memory, ag.obstacles, bump)
            ag.last = (x, y, th, nbrs, dec.u, dec.omega)
            c_idx.append(k)
            c_u.append(dec.u)
            c_w.append(dec.omega)
            if js:
                talk.append((ag, dec, x, y, th, js))
            case_counts[dec.case] += 1
        n_dec = len(c_idx)
        steps_done += n_dec

        # Jacobi: controls and messages go out only after everyone has decided.
        if talk:
            dist = world.pair_distances()
        world.set_controls(c_idx, c_u, c_w)
        sent += n_dec
        for ag, dec, x, y, th, js in talk:
            h = Heard(t, x, y, th, dec.u, dec.b, dec.nc, dec.jam, dec.b_silent)
            h_late = None
            k = ag.idx
            for j in js:
                if not is_a[j]:
                    continue
                at = link.decide(ag.id, ids[j], t, dist[(k, j) if k < j else (j, k)])
                if at is not None:
                    if at > t:
                        # delayed: it says so (build_neighbours hedges a channel's delay
                        # apart from silence)
                        if h_late is None:
                            h_late = h._replace(late=True)
                        line.push(at, (slot[j], ag.id, h_late))
                    else:
                        line.push(at, (slot[j], ag.id, h))
        for ag in agents:
            if not ag.alive:
                # A dead process sends nothing and the robot brakes; a frozen one's
                # robot plays the plan its last control carried, as the world's does.
                u = omega = 0.0
                if not ag.killed and ag.last is not None:
                    ag.lag += 1
                    u, omega, _how = late_command(ag.last[4], ag.last[5], ag.plan, ag.lag,
                                                  hold)
                world.set_control(ag.idx, u, omega)
        world.advance(n_sub)

        if progress is not None:
            now = time.perf_counter()
            if now - last_report > 0.5:
                last_report = now
                progress(world.t, sc.sim.duration, world.min_distance_so_far,
                         world.arrivals.count, len(agents))
    wall = time.perf_counter() - wall0
    sat = {"u": sum(a.memory.n_sat_u for a in agents),
           "omega": sum(a.memory.n_sat_omega for a in agents),
           "safe_speed": sum(a.memory.n_sat_safe for a in agents),
           "dropped_constraints": sum(a.memory.n_dropped for a in agents)}
    messages = {"sent": sent, "delivered": link.delivered, "dropped": link.dropped,
                "rejected": rejected, "age_p50": ages.quantile(0.5), "age_p99": ages.quantile(0.99)}
    runtime = {"wall_time": round(wall, 3), "control_steps": steps_done, "deadline_misses": 0}
    extra = {
        "faults": faults.applied,
        "saturation": sat,
        # control periods in which our rules beyond the paper steered (docs/reliability.md)
        "rules": {"escape": sum(a.memory.n_escape for a in agents),
                  "plane": sum(a.memory.n_plane for a in agents),
                  "guard": sum(a.memory.n_guard for a in agents),
                  "step_aside": sum(a.memory.n_yield for a in agents),
                  "detour": sum(a.memory.n_detour for a in agents),
                  "blocked_goal": sum(a.memory.n_blocked for a in agents)},
        "cases": {name: c for name, c in zip(CASES, case_counts, strict=True)},
        "rejected_by_reason": {"replay": rejected} if rejected else {},
    }
    summary = world.summary(mode="sim", messages=messages, runtime=runtime, extra=extra)
    return SimResult(summary, world)


def _apply_fault(ev: Any, t: float, by_id: dict[str, _Agent], link: LinkModel,
                 sc: Scenario, bump: AgentBump) -> None:
    kind = ev.kind
    targets = [by_id[x] for x in ev.targets if x in by_id]
    if kind == "kill":
        for a in targets:
            a.alive = False
            a.killed = True
    elif kind == "pause":
        for a in targets:
            if a.alive and a.last is not None:
                # what the agent process sent with its last control
                x, y, th, nbrs, u, omega = a.last
                a.plan = contingency(x, y, th, a.goal, nbrs, sc.params, sc.robust, a.memory,
                                     u, omega, plan_steps(sc.robust.plan_horizon,
                                                          sc.sim.control_period),
                                     a.obstacles, bump)
                a.lag = 0
            a.alive = False
    elif kind == "resume":
        for a in targets:
            if not a.killed:
                a.alive = True
    elif kind == "restart":
        for a in targets:
            # A new process: fresh memory, nothing heard yet, a new incarnation.
            a.alive = True
            a.killed = False
            a.memory = Memory(a.memory.period, a.id)
            a.heard = {}
            a.incarnation += 1
    elif kind == "partition":
        link.partition(ev.targets)
    elif kind == "heal":
        link.heal(ev.targets)
    elif kind == "degrade":
        link.set_override(ev.targets, degraded_link(sc.channel, ev.channel, sc.params.R_c))
    elif kind == "restore":
        link.set_override(ev.targets, None)
    else:  # pragma: no cover - the scenario validator rejects unknown kinds
        log.warning("unknown fault kind %r ignored", kind)

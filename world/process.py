"""The world process: ``zfleet world`` / ``python -m world``.

It owns the physics (``world.core``: kinematics at dt, class-B motion, the
safety record) and plays the radio channel (``world.channel``, the same link
model ``zfleet sim`` uses). Every control period it sends each live class-A
agent an ``Observation`` (odometry and the bodies within R_c), collects the
agents' controls, relays their state broadcasts to the receivers the link
model lets through (at exact simulated times), and integrates.

Two pacings: real time (``--speed X``: simulated time runs X times faster than
the wall clock; a control that has not arrived by its period's deadline is a
miss, and the robot plays the plan the last control carried, or holds that
control for 0.2 s, then brakes: ``world.core.late_command``) and ``--lockstep``
(the world advances a period only when every live agent's control for it has
arrived, or a timeout counts a miss), which with the link model's per-link
seeding gives the same summary, run after run.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from protocol import wire
from protocol.scenario import Scenario, ScenarioError, load_scenario
from world.channel import DelayLine, LinkConfig, LinkModel
from world.core import BRAKED, HELD, PLANNED, WorldCore, hold_periods, late_command
from world.faults import PROCESS_FAULTS, FaultClock, degraded_link
from world.summary import AgeStats

log = logging.getLogger(__name__)
# s: how long the world keeps saying the run is over while agents are still there,
# and how often
END_GRACE = 2.0
END_REPEAT = 0.2



_SETTLE = 0.3  # s of wall time between "all agents present" and the first period
# spans kept per agent in summary "brakes" (a robot braked on and off for a whole lossy
# run would otherwise grow the summary without bound); later ones are counted in
# late_controls only
_MAX_BRAKE_SPANS = 200


class WorldError(Exception):
    """A problem that stops the world (agents never showed up)."""


class WorldProcess:
    """One run of the world over a Zenoh session."""

    def __init__(self, scenario: Scenario, *, speed: float = 1.0, lockstep: bool = False,
                 start_timeout: float = 30.0, step_timeout: float = 2.0,
                 progress: Any = None, endpoints: str = "",
                 signalled: bool = False) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"--speed must be > 0, got {speed}")
        self.sc = scenario
        self.speed = speed
        self.lockstep = lockstep
        self.start_timeout = start_timeout
        self.step_timeout = step_timeout
        self.progress = progress
        self.endpoints = endpoints
        p = scenario.params
        self.core = WorldCore(scenario)
        self.fleet = scenario.net.fleet
        self.cell = scenario.net.cell or p.R_c
        self.period = scenario.sim.control_period
        self.n_sub = max(1, round(self.period / scenario.sim.dt))
        self.n_steps = max(1, round(scenario.sim.duration / self.period))
        # periods a robot keeps a last command that came with no plan (0.2 s)
        self.hold_periods = hold_periods(self.period)
        self.link = LinkModel(LinkConfig.from_channel(scenario.channel, p.R_c), scenario.sim.seed)
        self.line = DelayLine()
        self.a_ids = [self.core.ids[k] for k in self.core.a_idx.tolist()]
        self.alive: set[str] = set()
        self.ever_alive: set[str] = set()
        # liveliness changes after first sight: when the world saw an agent go
        # (killed, partitioned off its router) and come back (restarted)
        self.presence: list[dict[str, Any]] = []
        self.controls: dict[str, wire.Control] = {}
        self.tx: list[tuple[str, bytes, wire.State]] = []
        self.tx_step: dict[str, int] = {}  # sender -> step of its latest state
        self.ctrl_gate = wire.Gate(wire.Control, rate=4.0 / self.period, burst=8.0)
        self.tx_gate = wire.Gate(wire.State, rate=4.0 / self.period, burst=8.0)
        self.n_rx: dict[str, int] = dict.fromkeys(self.a_ids, 0)
        self.agent_rejected: dict[tuple[str, int], int] = {}
        self.agent_misses: dict[tuple[str, int], int] = {}
        self.ages = AgeStats()
        self.sent = 0
        self.delivered = 0
        self.applied = 0
        self.misses = 0
        # missed periods by what the robot did instead (PLANNED, HELD, BRAKED)
        self.late = [0, 0, 0]
        self.past_hold = 0  # of them, periods past the 0.2 s hold: braked without a plan
        self.lag_max = 0  # periods, the longest a command was late
        # per live agent, the spans of simulated time [t0, t1] (s) in which the world
        # braked its robot for want of a control (summary "brakes"): a fault-injection
        # test can then tell a robot that chose to stand from one that was stopped
        self.brakes: dict[str, list[list[float]]] = {}
        self._braking: dict[str, float] = {}  # open spans: agent → t0
        self._t_applied = 0.0  # s, the end of the last period whose controls were applied
        self.absent: dict[str, int] = {}  # consecutive lock-step misses per agent
        self.faults = FaultClock([f for f in scenario.faults if f.kind not in PROCESS_FAULTS])
        # zfleet run's launcher signals the processes at these simulated times; then
        # (``signalled``) the world marks whose robot has stopped avoiding
        # (world.safety). A world started on its own does not know whether anyone
        # signals them, so it counts every pair as always.
        process = [f for f in scenario.faults if f.kind in PROCESS_FAULTS]
        if process and not signalled:
            log.warning("the scenario's process faults (%s) are applied by zfleet run's "
                        "launcher; started on its own, without --signalled, this world "
                        "counts every pair as if the robots still ran",
                        ", ".join(sorted({f.kind for f in process})))
        self.process_faults = FaultClock(process if signalled else [])
        # Said in summary.json, so a reader knows which of the two ways were counted
        self.process_fault_mode = None if not process else (
            "signalled" if signalled else "unsignalled")
        # ... and, signalled, it starts its clock only once the launcher watches it
        self.await_launcher = bool(process) and signalled
        self.launcher_seen = False
        self.write_error: str | None = None  # writing the outputs failed (run_world)
        self.now = 0.0
        self.step = 0
        self.finished = False  # every step of the run was taken (not stopped by a signal)
        self._wake: asyncio.Event | None = None
        self._rx_pubs: dict[str, Any] = {}

    # -- inputs (loop thread) -----------------------------------------------------------
    def on_control(self, key: str, payload: bytes) -> None:
        msg = self.ctrl_gate.admit(key, payload, self.now)
        if msg is None:
            return
        if msg.step < self.step - 1:
            # An answer to a period long gone (a paused process catching up):
            # it must not drive the robot now.
            self.ctrl_gate.rejects.count(wire.STALE)
            return
        self.controls[msg.sender] = msg
        inc = (msg.sender, msg.incarnation)
        self.agent_rejected[inc] = msg.rejected
        self.agent_misses[inc] = msg.misses
        self._poke()

    def on_tx(self, batch: list[tuple[str, bytes]]) -> None:
        for key, payload in batch:
            msg = self.tx_gate.admit(key, payload, self.now)
            if msg is None:
                continue
            if msg.t < self.now - self.sc.robust.stale_timeout:
                self.tx_gate.rejects.count(wire.STALE)  # not worth relaying any more
                continue
            self.sent += 1
            self.tx.append((key, payload, msg))
            self.tx_step[msg.sender] = round(msg.t / self.period)
        self._poke()

    def on_launcher(self, key: str, alive: bool) -> None:
        if alive:
            self.launcher_seen = True
            self._poke()

    def on_alive(self, key: str, alive: bool) -> None:
        try:
            _, agent_id = wire.parse_alive_key(key)
        except wire.WireError:
            return
        if agent_id not in self.n_rx:
            return  # not a class-A agent of this scenario
        if alive:
            if agent_id in self.ever_alive and agent_id not in self.alive:
                self.presence.append({"t": round(self.now, 6), "id": agent_id,
                                      "event": "joined"})
            self.alive.add(agent_id)
            self.ever_alive.add(agent_id)
            self.absent.pop(agent_id, None)
        else:
            if agent_id in self.alive:
                self.presence.append({"t": round(self.now, 6), "id": agent_id,
                                      "event": "left"})
            self.alive.discard(agent_id)
        self._poke()

    def _poke(self) -> None:
        if self._wake is not None:
            self._wake.set()

    # -- run ------------------------------------------------------------------------------
    async def run(self, conf: Any, stop: asyncio.Event | None = None,
                  out: Path | None = None, plots: bool = True) -> dict[str, Any]:
        import zenoh

        from agent.net import EventBridge, LatestBridge, QueueBridge, install_signal_handlers

        loop = asyncio.get_running_loop()
        stop = stop or asyncio.Event()
        install_signal_handlers(loop, stop)
        self._wake = asyncio.Event()
        wall0 = time.perf_counter()
        with zenoh.open(conf) as session:
            ctrl_bridge = LatestBridge(loop, self.on_control)
            tx_bridge = QueueBridge(loop, self.on_tx)
            alive_bridge = EventBridge(loop, self.on_alive)
            launcher_bridge = EventBridge(loop, self.on_launcher)
            bridges = (ctrl_bridge, tx_bridge, alive_bridge, launcher_bridge)
            cc = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
            self._cc = cc
            obs_pubs = {i: session.declare_publisher(wire.obs_key(self.fleet, i),
                                                     congestion_control=cc,
                                                     priority=zenoh.Priority.REAL_TIME,
                                                     express=True) for i in self.a_ids}
            clock_pub = session.declare_publisher(wire.clock_key(self.fleet))
            subs = [
                session.declare_subscriber(wire.control_sub_key(self.fleet), ctrl_bridge.callback),
                session.declare_subscriber(wire.tx_sub_key(self.fleet), tx_bridge.callback),
                session.liveliness().declare_subscriber(wire.alive_sub_key(self.fleet),
                                                        alive_bridge.callback, history=True),
            ]
            if self.await_launcher:
                subs.append(session.liveliness().declare_subscriber(
                    wire.launcher_alive_key(self.fleet), launcher_bridge.callback,
                    history=True))
            token = session.liveliness().declare_token(wire.world_alive_key(self.fleet))
            self._session = session
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._main(stop, obs_pubs, clock_pub),
                                   name="world.main")
                summary = self._summary(time.perf_counter() - wall0)
                if out is not None:
                    try:
                        self.core.write_outputs(out, summary, plots=plots)
                    except OSError as e:
                        # the summary still goes out below, and run_world prints it
                        self.write_error = f"cannot write the outputs: {e}"
                        log.error("--out %s: %s", out, self.write_error)
                session.put(wire.summary_key(self.fleet), json.dumps(summary).encode())
                # The end of the run, which agents exit on: never dropped for congestion.
                end = wire.encode(wire.Clock(self.core.t, self.core.tick, self.speed, False))
                session.put(wire.clock_key(self.fleet), end,
                            congestion_control=zenoh.CongestionControl.BLOCK)
                # Said again until every agent has left, for at most END_GRACE: an agent
                # whose link to the router was down at that moment (its lease lost under
                # 20 % loss, netns test) otherwise waited --world-timeout for a world
                # that was gone.
                deadline = time.monotonic() + END_GRACE
                while self.alive and not stop.is_set() and time.monotonic() < deadline:
                    await asyncio.sleep(END_REPEAT)
                    session.put(wire.clock_key(self.fleet), end,
                                congestion_control=zenoh.CongestionControl.BLOCK)
                return summary
            finally:
                for b in bridges:
                    b.closed = True
                token.undeclare()
                for s in subs:
                    s.undeclare()
                for pub in (*obs_pubs.values(), *self._rx_pubs.values(), clock_pub):
                    pub.undeclare()
                self._rx_pubs.clear()

    async def _main(self, stop: asyncio.Event, obs_pubs: dict[str, Any], clock_pub: Any) -> None:
        await self._wait_for_agents(stop)
        await self._wait_for_launcher(stop)
        if not self.lockstep:
            # The last agents to appear were still starting up (imports, first
            # routes) a moment ago: let them settle before the clock starts, or the
            # first periods' deadlines are missed. Simulated time has not begun.
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(_SETTLE):
                    await stop.wait()  # ... but SIGTERM is not kept waiting
        wall0 = time.monotonic()
        for k in range(self.n_steps):
            if stop.is_set():
                break
            t = k * self.period
            self.now = t
            self.step = k
            for ev in self.faults.due(t):
                self._apply_fault(ev)
                self.faults.mark(ev, t)
            for ev in self.process_faults.due(t):
                self.core.note_process_fault(ev.kind, ev.targets)
            if self.lockstep:
                await self._deliver_lockstep(t)
            else:
                self._deliver(t)
            self._observe(k, t, obs_pubs)
            if self.lockstep:
                await self._collect_lockstep(k, t, stop, obs_pubs)
            else:
                await self._sleep_until(wall0 + (t + self.period) / self.speed, stop)
            self._apply_controls(k)
            self._relay(k, t)
            self.core.advance(self.n_sub)
            clock_pub.put(wire.encode(wire.Clock(self.core.t, self.core.tick, self.speed, True)))
            if self.progress is not None:
                self.progress(self.core.t, self.sc.sim.duration, self.core.min_distance_so_far,
                              self.core.arrivals.count, len(self.a_ids))
        else:
            self.finished = True

    async def _wait_for_launcher(self, stop: asyncio.Event) -> None:
        """Started --signalled, the world marks the process faults' robots at their
        times (world.safety): the launcher that applies them must be watching the
        clock before it starts, or an early fault is applied late (seen: a kill at
        1 s applied at 3.45 s, under load)."""
        if not self.await_launcher:
            return
        await self._wait_until(stop, lambda: self.launcher_seen, lambda: (
            f"started with --signalled, but zfleet run's launcher (liveliness "
            f"{wire.launcher_alive_key(self.fleet)}) did not appear within "
            f"{self.start_timeout:g} s; without it nobody applies the scenario's "
            "process faults: drop --signalled, or start the run with zfleet run"))
        log.info("world: the launcher watches the clock")

    async def _wait_for_agents(self, stop: asyncio.Event) -> None:
        def missing() -> str:
            gone = sorted(set(self.a_ids) - self.alive)
            return (f"{len(gone)} of {len(self.a_ids)} agents never appeared within "
                    f"{self.start_timeout:g} s: {', '.join(gone[:10])}"
                    f"{' ...' if len(gone) > 10 else ''} (world endpoints: "
                    f"{self.endpoints or 'zenoh defaults'}; multicast scouting is off, so "
                    "agents must --connect to them)")

        await self._wait_until(stop, lambda: not set(self.a_ids) - self.alive, missing)
        log.info("world: all %d agents present", len(self.a_ids))

    async def _wait_until(self, stop: asyncio.Event, ready: Callable[[], bool],
                          why: Callable[[], str]) -> None:
        """Until ``ready()`` (woken by presence events), at most --start-timeout; then
        WorldError(why())."""
        deadline = time.monotonic() + self.start_timeout
        while not stop.is_set() and not ready():
            left = deadline - time.monotonic()
            if left <= 0:
                raise WorldError(why())
            self._wake.clear()
            try:
                async with asyncio.timeout(min(left, 0.5)):
                    await self._wake.wait()
            except TimeoutError:
                pass

    async def _deliver_lockstep(self, t: float) -> None:
        """Lock-step delivery: a receiver's subscription to a cell it has just
        moved next to may still be on its way to us, and a put before it
        arrives is lost. Wait (briefly) until each publisher has a match."""
        due = self.line.pop_due(t + 1e-9)
        if not due:
            return
        deadline = time.monotonic() + 1.0
        for rid, key, payload in due:
            pub = self._rx_publisher(key)
            while not pub.matching_status.matching and time.monotonic() < deadline:
                await asyncio.sleep(0.0005)
            pub.put(payload)
            self.n_rx[rid] += 1
            self.delivered += 1

    def _rx_publisher(self, key: str) -> Any:
        pub = self._rx_pubs.get(key)
        if pub is None:
            import zenoh

            if len(self._rx_pubs) > 4096:  # bounded: drop the oldest publisher
                self._rx_pubs.pop(next(iter(self._rx_pubs))).undeclare()
            pub = self._session.declare_publisher(key, congestion_control=self._cc,
                                                  priority=zenoh.Priority.REAL_TIME,
                                                  express=True)
            self._rx_pubs[key] = pub
        return pub

    def _deliver(self, t: float) -> None:
        for rid, key, payload in self.line.pop_due(t + 1e-9):
            self._rx_publisher(key).put(payload)
            self.n_rx[rid] += 1
            self.delivered += 1

    def _observe(self, k: int, t: float, obs_pubs: dict[str, Any],
                 only: list[str] | None = None) -> None:
        core = self.core
        nbrs_of = core.neighbours_of()
        poses = core.poses.tolist()
        speeds = core.controls[:, 0].tolist()
        ids = core.ids
        is_a = core.is_a.tolist()
        for aid in self.a_ids if only is None else only:
            if aid not in self.alive:
                continue
            i = core.index[aid]
            bodies = tuple(wire.Body(ids[j], poses[j][0], poses[j][1], poses[j][2], speeds[j],
                                     not is_a[j]) for j in nbrs_of.get(i, ()))
            x, y, th = poses[i]
            obs = wire.Observation(t, k, x, y, th, bodies[: wire.MAX_BODIES],
                                   self.n_rx[aid])
            obs_pubs[aid].put(wire.encode(obs))

    async def _collect_lockstep(self, k: int, t: float, stop: asyncio.Event,
                                obs_pubs: dict[str, Any]) -> None:
        deadline = time.monotonic() + self.step_timeout
        resend = time.monotonic() + 0.1
        while not stop.is_set():
            waiting = [a for a in self.alive
                       if self.absent.get(a, 0) < 3
                       and not (a in self.controls and self.controls[a].step == k
                                and self.tx_step.get(a) == k)]
            if not waiting:
                return
            now = time.monotonic()
            if now >= deadline:
                for a in waiting:
                    self.absent[a] = self.absent.get(a, 0) + 1
                return
            if now >= resend:
                # An observation can be lost while an agent's subscription is still
                # propagating: ask again (agents ignore steps they have answered).
                self._observe(k, t, obs_pubs, only=waiting)
                resend = now + 0.1
            self._wake.clear()
            try:
                async with asyncio.timeout(min(deadline, resend) - now):
                    await self._wake.wait()
            except TimeoutError:
                pass

    async def _sleep_until(self, wall: float, stop: asyncio.Event) -> None:
        left = wall - time.monotonic()
        if left > 0:
            try:
                async with asyncio.timeout(left):
                    await stop.wait()
            except TimeoutError:
                pass
        else:
            await asyncio.sleep(0)  # let the bridges drain even when behind

    def _apply_controls(self, k: int) -> None:
        core = self.core
        t = k * self.period
        self._t_applied = t + self.period
        for aid in self.a_ids:
            i = core.index[aid]
            c = self.controls.get(aid)
            braked = False
            if aid in self.alive and c is not None and c.step == k:
                core.set_control(i, c.u, c.omega)
                self.applied += 1
                self.absent.pop(aid, None)
                for a in c.ages:
                    self.ages.add(a)
            elif aid in self.alive and c is not None:
                # Late: the robot's watchdog plays the agent's plan, holds, or brakes.
                self.misses += 1
                lag = k - c.step
                u, omega, how = late_command(c.u, c.omega, c.plan, lag, self.hold_periods)
                core.set_control(i, u, omega)
                self.late[how] += 1
                if lag > self.hold_periods:
                    self.past_hold += 1
                self.lag_max = max(self.lag_max, lag)
                braked = how == BRAKED
            else:
                if aid in self.alive:
                    self.misses += 1
                    self.late[BRAKED] += 1
                    braked = True
                core.set_control(i, 0.0, 0.0)  # silent, dead or frozen: the robot brakes
            if braked:
                self._braking.setdefault(aid, t)
            elif aid in self._braking:  # (a stopped process is not braked for lateness)
                self._close_brake(aid, t)

    def _close_brake(self, aid: str, t: float) -> None:
        spans = self.brakes.setdefault(aid, [])
        t0 = self._braking.pop(aid)
        if len(spans) < _MAX_BRAKE_SPANS:
            spans.append([round(t0, 6), round(t, 6)])

    def _relay(self, k: int, t: float) -> None:
        """Play the radio channel for this period's broadcasts."""
        if not self.tx:
            return
        batch = self.tx
        self.tx = []
        if self.lockstep:
            batch.sort(key=lambda item: (item[2].sender, item[2].seq))
        core = self.core
        nbrs_of = core.neighbours_of()
        dist = core.pair_distances()
        is_a = core.is_a.tolist()
        for _key, payload, msg in batch:
            i = core.index.get(msg.sender)
            if i is None or not is_a[i]:
                continue
            cx, cy = wire.cell_of(msg.x, msg.y, self.cell)
            t_send = msg.t if self.lockstep else t
            for j in nbrs_of.get(i, ()):
                if not is_a[j]:
                    continue
                rid = core.ids[j]
                d = dist[(i, j) if i < j else (j, i)]
                at = self.link.decide(msg.sender, rid, t_send, d)
                if at is not None:
                    self.line.push(at, (rid, wire.rx_key(self.fleet, rid, cx, cy, msg.sender),
                                        payload))

    def _apply_fault(self, ev: Any) -> None:
        if ev.kind == "partition":
            self.link.partition(ev.targets)
        elif ev.kind == "heal":
            self.link.heal(ev.targets)
        elif ev.kind == "degrade":
            self.link.set_override(ev.targets, degraded_link(self.sc.channel, ev.channel,
                                                             self.sc.params.R_c))
        elif ev.kind == "restore":
            self.link.set_override(ev.targets, None)

    def _brake_spans(self) -> dict[str, list[list[float]]]:
        """self.brakes with the spans still open ended where the run's controls did."""
        out = {aid: [list(p) for p in spans] for aid, spans in self.brakes.items()}
        for aid, t0 in self._braking.items():
            spans = out.setdefault(aid, [])
            if len(spans) < _MAX_BRAKE_SPANS:
                spans.append([round(t0, 6), round(self._t_applied, 6)])
        return dict(sorted(out.items()))

    def _summary(self, wall: float) -> dict[str, Any]:
        rejected = (self.ctrl_gate.rejects.total + self.tx_gate.rejects.total
                    + sum(self.agent_rejected.values()))
        by_reason = {k: v for k, v in self.tx_gate.rejects.as_dict().items() if v}
        for k, v in self.ctrl_gate.rejects.as_dict().items():
            if v:
                by_reason[k] = by_reason.get(k, 0) + v
        messages = {"sent": self.sent, "delivered": self.link.delivered,
                    "dropped": self.link.dropped,
                    "rejected": rejected, "age_p50": self.ages.quantile(0.5),
                    "age_p99": self.ages.quantile(0.99)}
        runtime = {"wall_time": round(wall, 3), "control_steps": self.applied,
                   "deadline_misses": self.misses}
        extra = {"faults": self.faults.applied,
                 "rejected_by_reason": by_reason,
                 "agent_deadline_misses": sum(self.agent_misses.values()),
                 "brakes": self._brake_spans(),
                 "late_controls": {"planned": self.late[PLANNED], "held": self.late[HELD],
                                   "braked": self.late[BRAKED], "past_hold": self.past_hold,
                                   "longest": self.lag_max},
                 "pacing": "lockstep" if self.lockstep else f"speed {self.speed:g}",
                 "agents_seen": sorted(self.ever_alive),
                 "presence": self.presence,
                 "relayed": self.delivered,
                 "process_faults": self.process_fault_mode}
        return self.core.summary(mode="run", messages=messages, runtime=runtime, extra=extra)


# ---------------------------------------------------------------------------- CLI
def add_world_args(p: argparse.ArgumentParser) -> None:
    from agent.net import add_zenoh_args, positive, speed_factor

    p.add_argument("scenario", nargs="?", default=os.environ.get("ZFLEET_SCENARIO"),
                   help="scenario file or bundled name (default: $ZFLEET_SCENARIO, else "
                        "the bundled default)")
    p.add_argument("--out", type=Path, default=None, help="output folder")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario override; repeatable")
    p.add_argument("--speed", type=speed_factor, default=1.0,
                   help="simulated seconds per wall-clock second (default 1)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance only when every live agent has answered (reproducible)")
    p.add_argument("--start-timeout", type=positive, default=30.0,
                   help="seconds to wait for every class-A agent to appear")
    p.add_argument("--step-timeout", type=positive, default=2.0,
                   help="lock-step: wall seconds to wait for a period's controls")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--signalled", action="store_true",
                   help="zfleet run's launcher sets this when it applies the scenario's "
                        "kill/pause/resume/restart faults: the world then waits for the "
                        "launcher's liveliness token before its clock starts, and counts "
                        "the robots those faults stop as class-B")
    add_zenoh_args(p)


def run_world(args: argparse.Namespace) -> int:
    from agent.net import config_from_args, one_host_default, zenoh_reason
    from world.cli import ProgressLine, _print_outcome, default_out, prepare_out

    try:
        sc = load_scenario(args.scenario, args.overrides)
        one_host_default(args, listen=True)
        conf = config_from_args(args)
        progress = ProgressLine()
        w = WorldProcess(sc, speed=args.speed, lockstep=args.lockstep,
                         start_timeout=args.start_timeout, step_timeout=args.step_timeout,
                         progress=progress,
                         endpoints=", ".join(args.listen + args.connect),
                         signalled=args.signalled)
    except ScenarioError as e:
        for path, msg in e.problems:
            print(f"error: {path}: {msg}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = args.out or default_out(sc.name, "run")
    bad = prepare_out(out, create=False)
    if bad:
        print(f"error: --out {out}: {bad}", file=sys.stderr)
        return 2
    import zenoh

    try:
        summary = asyncio.run(w.run(conf, out=out, plots=not args.no_plots))
    except zenoh.ZError as e:
        progress.close()
        print(f"error: zenoh: {zenoh_reason(e)} "
              f"(endpoints: {w.endpoints or 'from the config file'})",
              file=sys.stderr)
        return 1
    except BaseExceptionGroup as eg:  # from the TaskGroup
        progress.close()
        errors = [e for e in eg.exceptions if isinstance(e, WorldError)]
        if not errors or len(errors) != len(eg.exceptions):
            raise
        for e in errors:
            print(f"error: {e}", file=sys.stderr)
        return 1
    progress.close()
    if w.write_error:
        print(json.dumps(summary, indent=2))
        print(f"error: --out {out}: {w.write_error} (the summary is above)", file=sys.stderr)
        return 1
    _print_outcome(summary, out)
    if not w.finished:
        # interfaces.md: 0 only for a run that completed (its summary covers what ran)
        print(f"world: stopped at t = {w.core.t:.2f} s of {sc.sim.duration:g} s; the outputs "
              "cover the run so far", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    import zenoh

    p = argparse.ArgumentParser(prog="python -m world", description=__doc__.splitlines()[0])
    p.add_argument("-v", "--verbose", action="count", default=0)
    add_world_args(p)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(asctime)s world %(levelname)s %(message)s")
    zenoh.init_log_from_env_or("error")
    return run_world(args)

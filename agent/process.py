"""One class-A agent as its own OS process: ``zfleet agent`` / ``python -m agent``.

An asyncio loop around one Zenoh session. Every control period the world sends
the agent an ``Observation`` (its own pose, the bodies within R_c); the agent
merges it with the last state it heard from each class-A neighbour (relayed by
the world, which plays the radio channel), calls the protocol's ``decide`` (the
same function ``zfleet sim`` calls), sends its control to the world and
broadcasts its state under its current region cell.

Keys (all built in ``protocol.wire``): the agent publishes its state on
``tx/cell/<cx>/<cy>/state/<id>`` through a declared publisher, moved when it
changes cell, and subscribes to ``rx/<id>/cell/<cx>/<cy>/state/*`` for the 3×3
cells around its own, so what reaches it grows with local density, not with
fleet size. Presence is a liveliness token; the world's own token tells the
agent when the run is over.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys
import time
from typing import Any

from protocol import wire
from protocol.contingency import contingency, needs_plan, plan_steps
from protocol.decision import (
    Goal,
    Heard,
    Memory,
    Neighbour,
    Sensed,
    build_neighbours,
    decide,
    kernel_built,
    kernel_from_env,
)
from protocol.fields import AgentBump, ObstacleGeom
from protocol.scenario import Scenario, ScenarioError, load_scenario

log = logging.getLogger(__name__)

_RX_WAIT = 0.2  # of a control period: how long real time waits for states still in flight


class AgentError(Exception):
    """A problem that stops the agent (bad id, no world found)."""


class Agent:
    """State and logic of one agent process; ``run`` drives it over Zenoh."""

    def __init__(self, scenario: Scenario, agent_id: str, *, world_timeout: float = 30.0,
                 incarnation: int | None = None, speed: float = 1.0,
                 lockstep: bool = False) -> None:
        spec = next((a for a in scenario.agents if a.id == agent_id), None)
        if spec is None:
            known = ", ".join(a.id for a in scenario.class_a)
            raise AgentError(f"--id {agent_id!r} is not an agent of scenario "
                             f"{scenario.name!r} (class-A ids: {known})")
        if spec.cls != "A":
            raise AgentError(f"--id {agent_id!r} is class-B: class-B agents have no process")
        self.sc = scenario
        self.id = agent_id
        self.params = scenario.params
        self.robust = scenario.robust
        self.fleet = scenario.net.fleet
        self.cell = scenario.net.cell or self.params.R_c
        self.period = scenario.sim.control_period
        self.goal = Goal.make(*spec.goal)
        p = self.params
        self.obstacles = tuple(ObstacleGeom.make(o.center[0], o.center[1], o.radius, o.blend,
                                                 p.rho, p.rho_eps, self.goal.x, self.goal.y)
                               for o in scenario.obstacles)
        self.bump = AgentBump(p.d_r, p.d_c)
        self.memory = Memory(self.period, spec.id)
        self.plan_steps = plan_steps(self.robust.plan_horizon, self.period)
        self.b_speed = {b.id: float(b.speed) for b in scenario.class_b}
        self.world_timeout = world_timeout
        self.speed = speed  # the world's time factor: lateness is judged in simulated time
        self.lockstep = lockstep  # the world waits for us: there is no deadline to miss
        self.incarnation = incarnation if incarnation is not None else time.time_ns()
        self.seq = 0
        self.heard: dict[str, Heard] = {}
        # Up to 4 states per control period per sender, bursts of 8: more is a flood.
        self.gate = wire.Gate(wire.State, rate=4.0 / self.period, burst=8.0)
        self.last_step = -1
        self.now = 0.0  # simulated time of the last observation
        self.steps = 0
        self.misses = 0
        self.obs_rejected = 0
        self._obs: tuple[bytes, float] | None = None
        self._obs_event: asyncio.Event | None = None
        self._subs: dict[tuple[int, int], Any] = {}
        self._cell_now: tuple[int, int] | None = None
        # m: pre-subscribe this close to a cell border (≥ 0.25 s of travel at u_max)
        self._border_margin = min(0.25 * self.params.u_max, 0.45 * self.cell)
        self._start = spec.start
        self._tx_pub: Any = None
        self._session: Any = None
        self._rx_bridge: Any = None
        # the world's delivery count minus ours, as of the last observation (see
        # _await_deliveries); None until the first one
        self._rx_base: int | None = None

    # -- inputs (on the loop thread) ----------------------------------------------
    def on_rx(self, key: str, payload: bytes) -> None:
        msg = self.gate.admit(key, payload, self.now)
        if msg is None:
            return
        # The world relays, so the key names the receiver: make sure it is us.
        if wire.parse_rx_key(key)[1] != self.id:
            self.gate.rejects.count(wire.ID_MISMATCH)
            return
        if msg.t < self.now - self.robust.stale_timeout:
            self.gate.rejects.count(wire.STALE)  # too old to use: it would count as silence
            return
        # late: sent before our last observation (world clock), so it arrived after it
        self.heard[msg.sender] = Heard(msg.t, msg.x, msg.y, msg.theta, msg.u, msg.b, msg.nc,
                                       msg.jam, msg.b_silent, msg.t < self.now)

    def on_obs(self, key: str, payload: bytes) -> None:
        self._obs = (payload, time.monotonic())
        if self._obs_event is not None:
            self._obs_event.set()

    # -- one control period ---------------------------------------------------------
    def step(self, obs: wire.Observation, late: bool,
             plan: bool = True) -> tuple[wire.State, wire.Control]:
        """Decide for one observation; returns the state to broadcast and the control,
        with its contingency plan unless ``plan`` is false."""
        if self.last_step >= 0 and obs.step > self.last_step + 1:
            self.misses += obs.step - self.last_step - 1  # periods we never answered
        self.last_step = obs.step
        self.now = obs.t
        sensed = [Sensed(b.id, b.x, b.y, b.theta, b.speed, b.is_b, obs.t) for b in obs.bodies]
        nbrs = build_neighbours(obs.t, obs.x, obs.y, self.params, self.robust, self.heard,
                                sensed, self.b_speed, self.id, self.memory)
        if late:
            self.misses += 1
        if late and self.robust.brake_on_miss and not needs_plan(nbrs):
            # Our answer would arrive after its period started: stop rather than act
            # on a stale picture. (Not with a class-B in view: stopping in its path is
            # what the plan is for, and the world may be playing ours; below.)
            u = omega = 0.0
            phi, b, mu, nc = obs.theta, any(n.is_b for n in nbrs), False, True
            jam = False
            b_silent = b and all(n.silent for n in nbrs if n.is_b)
            plan = ()
        else:
            d = decide(obs.x, obs.y, obs.theta, self.goal, nbrs, self.params, self.robust,
                       self.memory, self.obstacles, self.bump)
            u, omega, phi, b, mu, nc, jam = d.u, d.omega, d.phi, d.b, d.mu, d.nc, d.jam
            b_silent = d.b_silent
            # Late with a class-B in view, the plan is made all the same: without one
            # the world would hold this command for 0.2 s and brake, in its path.
            plan = (contingency(obs.x, obs.y, obs.theta, self.goal, nbrs, self.params,
                                self.robust, self.memory, u, omega, self.plan_steps,
                                self.obstacles, self.bump) if plan or late else ())
        self.steps += 1
        self.seq += 1
        ages = tuple(round(n.age, 6) for n in nbrs if not n.is_b)[: wire.MAX_AGES]
        state = wire.State(self.id, self.incarnation, self.seq, obs.t, obs.x, obs.y, obs.theta,
                           u, phi, b, mu, nc, jam, b_silent)
        ctrl = wire.Control(self.id, self.incarnation, self.seq, obs.t, u, omega, obs.step,
                            self.gate.rejects.total + self.obs_rejected, self.misses, ages,
                            plan)
        return state, ctrl

    # -- Zenoh -----------------------------------------------------------------------
    def _move_to_cell(self, x: float, y: float) -> None:
        """Keep the subscriptions on the 3×3 block around our cell and the
        publisher on our cell. Near a border the block of the cell we are
        about to enter is subscribed already: a new subscription takes a few
        milliseconds to reach the world, and anything sent meanwhile is lost."""
        import zenoh

        m = self._border_margin
        wanted: set[tuple[int, int]] = set()
        for px, py in ((x - m, y - m), (x + m, y - m), (x - m, y + m), (x + m, y + m)):
            wanted.update(wire.cells_around(*wire.cell_of(px, py, self.cell)))
        for c in list(self._subs):
            if c not in wanted:
                self._subs.pop(c).undeclare()
        for c in wanted:
            if c not in self._subs:
                self._subs[c] = self._session.declare_subscriber(
                    wire.rx_sub_key(self.fleet, self.id, c[0], c[1]), self._rx_bridge.callback)
        cx, cy = wire.cell_of(x, y, self.cell)
        if (cx, cy) == self._cell_now:
            return
        if self._tx_pub is not None:
            self._tx_pub.undeclare()
        self._tx_pub = self._session.declare_publisher(
            wire.tx_key(self.fleet, cx, cy, self.id),
            congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.REAL_TIME,
            express=True)
        self._cell_now = (cx, cy)

    def _warm_up(self) -> None:
        """Run the decision and the wire codec once on a made-up crowd, with a
        throw-away memory, before the world can start the clock: the first real
        period was measured taking 20-30 ms (cold code paths and allocations) and
        missing its deadline."""
        x, y, th = self._start
        mem = Memory(self.period)
        nbrs = [Neighbour("warm-a", x + 1.0, y, th, 0.3, 0.05, False, True, False,
                          self.params.u_max, 0.05),
                Neighbour("warm-b", x, y + 1.0, th, 0.3, 0.0, True, False, False, 0.3, 0.0)]
        for _ in range(3):
            d = decide(x, y, th, self.goal, nbrs, self.params, self.robust, mem,
                       self.obstacles, self.bump)
        plan = contingency(x, y, th, self.goal, nbrs, self.params, self.robust, mem, d.u,
                           d.omega, self.plan_steps, self.obstacles, self.bump)
        obs = wire.Observation(0.0, 0, x, y, th, (wire.Body("warm-a", x + 1.0, y, th, 0.3,
                                                            False),), 0)
        wire.decode(wire.encode(obs), wire.Observation)
        wire.encode(wire.Control(self.id, self.incarnation, 0, 0.0, d.u, d.omega, 0, 0, 0,
                                 (0.05,), plan))
        wire.encode(wire.State(self.id, self.incarnation, 0, 0.0, x, y, th, d.u, d.phi,
                               d.b, d.mu, d.nc, d.jam, d.b_silent))

    async def run(self, conf: Any, stop: asyncio.Event | None = None) -> int:
        """Run until the world goes away, ``stop`` is set, or SIGTERM/SIGINT."""
        import zenoh

        from agent.net import EventBridge, LatestBridge, install_signal_handlers

        loop = asyncio.get_running_loop()
        stop = stop or asyncio.Event()
        install_signal_handlers(loop, stop)
        self._obs_event = asyncio.Event()
        world_seen = asyncio.Event()
        world_done = asyncio.Event()  # the run is over: the world said so, or it is lost for good
        self._world_lost_at: float | None = None

        def on_world(key: str, alive: bool) -> None:
            # A DELETE is also what a client sees when *it* loses the router, or the
            # world's lease expires across a partition: Zenoh re-dials, the token comes
            # back. Only the world's end-of-run clock, or a long absence, ends the run.
            if alive:
                world_seen.set()
                if self._world_lost_at is not None:
                    log.warning("agent %s: world back after %.1f s", self.id,
                                time.monotonic() - self._world_lost_at)
                self._world_lost_at = None
            elif self._world_lost_at is None:
                log.warning("agent %s: world presence lost; waiting up to %g s for it",
                            self.id, self.world_timeout)
                self._world_lost_at = time.monotonic()

        def on_clock(key: str, payload: bytes) -> None:
            try:
                clk = wire.decode(payload, wire.Clock)
            except wire.WireError:
                self.obs_rejected += 1
                return
            if not clk.running:
                world_done.set()

        with zenoh.open(conf) as session:
            self._session = session
            self._rx_bridge = LatestBridge(loop, self.on_rx)
            obs_bridge = LatestBridge(loop, self.on_obs, max_keys=1)
            world_bridge = EventBridge(loop, on_world)
            clock_bridge = LatestBridge(loop, on_clock, max_keys=1)
            bridges = (self._rx_bridge, obs_bridge, world_bridge, clock_bridge)
            ctrl_pub = session.declare_publisher(
                wire.control_key(self.fleet, self.id),
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME, express=True)
            obs_sub = session.declare_subscriber(wire.obs_key(self.fleet, self.id),
                                                 obs_bridge.callback)
            world_sub = session.liveliness().declare_subscriber(
                wire.world_alive_key(self.fleet), world_bridge.callback, history=True)
            clock_sub = session.declare_subscriber(wire.clock_key(self.fleet),
                                                   clock_bridge.callback)
            self._move_to_cell(self._start[0], self._start[1])
            self._warm_up()
            # Presence last: once the world sees us, our subscriptions are in place.
            token = session.liveliness().declare_token(wire.alive_key(self.fleet, self.id))
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._control_loop(stop, world_seen, world_done, ctrl_pub),
                                   name=f"agent[{self.id}].control")
                    tg.create_task(self._watch_world(stop, world_done),
                                   name=f"agent[{self.id}].watch-world")
                return 0
            finally:
                for b in bridges:
                    b.closed = True
                for s in (*self._subs.values(), obs_sub, world_sub, clock_sub):
                    s.undeclare()
                self._subs.clear()
                if self._tx_pub is not None:
                    self._tx_pub.undeclare()
                ctrl_pub.undeclare()
                token.undeclare()
                self._session = None

    async def _watch_world(self, stop: asyncio.Event, world_done: asyncio.Event) -> None:
        """End the run when the world is over; fail when it has been lost too long."""
        while not stop.is_set() and not world_done.is_set():
            lost = self._world_lost_at
            if lost is not None and time.monotonic() - lost > self.world_timeout:
                world_done.set()
                raise AgentError(f"agent {self.id}: the world process has been gone for "
                                 f"more than {self.world_timeout:g} s (--world-timeout)")
            try:
                async with asyncio.timeout(0.25):
                    await _first(stop, world_done)
            except TimeoutError:
                pass

    async def _control_loop(self, stop: asyncio.Event, world_seen: asyncio.Event,
                            world_done: asyncio.Event, ctrl_pub: Any) -> None:
        try:
            async with asyncio.timeout(self.world_timeout):
                await _first(world_seen, stop, world_done)
        except TimeoutError:
            raise AgentError(f"agent {self.id}: no world process found within "
                             f"{self.world_timeout:g} s (check the --connect endpoints; "
                             "multicast scouting is off)") from None
        if stop.is_set() or world_done.is_set():
            return
        log.info("agent %s: world found, running", self.id)
        assert self._obs_event is not None
        idle = max(10.0, 50 * self.period)
        while not stop.is_set() and not world_done.is_set():
            self._obs_event.clear()
            if self._obs is None:
                try:
                    async with asyncio.timeout(idle):
                        await _first(self._obs_event, stop, world_done)
                except TimeoutError:
                    log.warning("agent %s: no observation for %.0f s", self.id, idle)
                    continue
                if self._obs is None:
                    continue
            payload, received = self._obs
            self._obs = None
            try:
                obs = wire.decode(payload, wire.Observation)
            except wire.WireError as e:
                self.obs_rejected += 1
                log.debug("rejected observation: %s", e)
                continue
            if obs.step <= self.last_step:
                continue  # a duplicate or an old one
            await self._await_deliveries(obs.n_rx)
            self._move_to_cell(obs.x, obs.y)
            behind = 0.0 if self.lockstep else (time.monotonic() - received) * self.speed
            # Running behind (half a period gone already): no plan this time. It costs
            # about 20 decisions, and on an overloaded machine computing it would make
            # every agent later still; the world holds the last command instead.
            state, ctrl = self.step(obs, behind > self.period, behind <= 0.5 * self.period)
            self._tx_pub.put(wire.encode(state))
            ctrl_pub.put(wire.encode(ctrl))

    async def _await_deliveries(self, n_rx: int) -> None:
        """The world says how many states it has delivered to us so far, the last of
        them just before this observation: wait (briefly) until they are all in.

        Zenoh runs subscriber callbacks on several threads, so a state put before
        the observation can still reach us just after it: measured, 9 % of the
        neighbour information used at 20 agents in real time was a period older
        than it had to be, with the newer state arriving 0.1-17 ms after the
        decision. Lock-step waits up to 1 s, so that the run is reproducible; real
        time up to _RX_WAIT of a period (20 %: with 10 % the age p99 stayed at two
        periods in 5 of 8 runs, 20 % brought it to one in 3 of 3). ``_rx_base``, the
        difference between the world's count and ours, is re-calibrated at every
        observation: what does not come in time (dropped, late) is not waited for
        again, and states sent to a previous process with our id never are.
        """
        bridge = self._rx_bridge
        if self._rx_base is None:
            # This process's first observation. The world's count is per agent id
            # and runs on across a restart, while our bridge counts from 0: take the
            # difference as the starting point instead of waiting for states that
            # went to the previous process (a fresh fleet starts at 0 - 0).
            self._rx_base = n_rx - bridge.received
        if n_rx <= 0:
            return
        want = n_rx - self._rx_base
        if bridge.received < want:
            limit = 1.0 if self.lockstep else _RX_WAIT * self.period / self.speed
            deadline = time.monotonic() + limit
            while bridge.received < want and time.monotonic() < deadline:
                await asyncio.sleep(0.0002)
        # Re-calibrate every period, either way: what is still missing is written off,
        # and a surplus (a written-off state turning up, a stray sample) does not
        # stop us waiting for the next period's states.
        self._rx_base = n_rx - bridge.received
        bridge.flush()


async def _first(*events: asyncio.Event) -> None:
    """Wait until any of ``events`` is set."""
    waiters = [asyncio.ensure_future(e.wait()) for e in events]
    try:
        await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for w in waiters:
            w.cancel()


# ---------------------------------------------------------------------------- CLI
def add_agent_args(p: argparse.ArgumentParser) -> None:
    from agent.net import add_zenoh_args, positive, speed_factor

    p.add_argument("scenario", nargs="?", default=os.environ.get("ZFLEET_SCENARIO"),
                   help="scenario file or bundled name (default: $ZFLEET_SCENARIO, "
                        "else the bundled default)")
    p.add_argument("--id", default=os.environ.get("AGENT_ID"),
                   help="this agent's id in the scenario (default: $AGENT_ID)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario override, as for zfleet sim; repeatable")
    p.add_argument("--world-timeout", type=positive, default=30.0,
                   help="seconds to wait for the world process before giving up")
    p.add_argument("--speed", type=speed_factor, default=1.0,
                   help="the world's time factor (to judge lateness in simulated time)")
    p.add_argument("--lockstep", action="store_true",
                   help="the world runs lock-stepped: no control deadline to miss")
    add_zenoh_args(p)


def run_agent(args: argparse.Namespace) -> int:
    from agent.net import config_from_args, one_host_default, zenoh_reason

    if not args.id:
        print("error: --id: required (or set AGENT_ID)", file=sys.stderr)
        return 2
    try:
        sc = load_scenario(args.scenario, args.overrides)
        agent = Agent(sc, args.id, world_timeout=args.world_timeout, speed=args.speed,
                      lockstep=args.lockstep)
        one_host_default(args, listen=False)
        conf = config_from_args(args)
    except ScenarioError as e:
        for path, msg in e.problems:
            print(f"error: {path}: {msg}", file=sys.stderr)
        return 2
    except (AgentError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    import zenoh

    try:
        return asyncio.run(agent.run(conf))
    except zenoh.ZError as e:  # e.g. a client that cannot reach its router
        print(f"error: zenoh: {zenoh_reason(e)} "
              f"(connect: {', '.join(args.connect) or 'from the config'})",
              file=sys.stderr)
        return 1
    except BaseExceptionGroup as eg:  # from the TaskGroup
        errors = [e for e in eg.exceptions if isinstance(e, AgentError)]
        if not errors or len(errors) != len(eg.exceptions):
            raise
        for e in errors:
            print(f"error: {e}", file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    import zenoh

    p = argparse.ArgumentParser(prog="python -m agent", description=__doc__.splitlines()[0])
    p.add_argument("-v", "--verbose", action="count", default=0)
    add_agent_args(p)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(asctime)s agent %(levelname)s %(message)s")
    try:
        log.debug("decide()'s searches on the %s kernel", kernel_from_env(os.environ))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not kernel_built():
        log.warning("protocol._fast was not built at install: decide() runs its pure-Python "
                    "reference (the same decisions, about 5x slower in a crowd)")
    zenoh.init_log_from_env_or("error")
    return run_agent(args)

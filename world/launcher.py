"""``zfleet run``: the whole fleet on one host, for real.

Starts one world process and one OS process per class-A agent (``python -m
world`` / ``python -m agent``, so ``ps`` shows each), wired over Zenoh with an
explicit TCP endpoint on 127.0.0.1 (no router, no multicast). The world prints
progress; the launcher applies the scenario's process faults (kill, pause,
resume, restart) with real signals at their simulated times, waits for the
world to finish, stops every child and merges what it did into summary.json.

No orphans, ever: children get SIGTERM then SIGKILL on completion, error,
Ctrl-C or SIGTERM, and each child also has the kernel's parent-death signal
set, so even a SIGKILLed launcher takes its fleet with it.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from protocol.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from world.faults import PROCESS_FAULTS

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Fleet:
    """The child processes of one run and what was done to them."""

    def __init__(self, scenario: Scenario, spec: str | None, overrides: list[str], out: Path,
                 *, speed: float, lockstep: bool, endpoint: str, plots: bool = True,
                 verbose: int = 0) -> None:
        self.sc = scenario
        self.spec = spec
        self.overrides = overrides
        self.out = out
        self.speed = speed
        self.lockstep = lockstep
        self.endpoint = endpoint
        self.plots = plots
        self.verbose = verbose
        self.world: subprocess.Popen | None = None
        self.agents: dict[str, subprocess.Popen] = {}
        self.history: dict[str, list[int]] = {}  # every pid an agent id has had
        self.applied: list[dict[str, Any]] = []
        self.logs = out / "logs"

    def _common(self) -> list[str]:
        args = []
        for o in self.overrides:
            args += ["--set", o]
        return args + ["-v"] * self.verbose

    def _scenario(self) -> list[str]:
        # Always named: a child given none would read $ZFLEET_SCENARIO (the compose
        # images' default) and could run another scenario than the one we loaded. Last,
        # after "--": a file called "-x.toml" is not a flag.
        return ["--", self.spec or DEFAULT_SCENARIO]

    def _spawn(self, argv: list[str], log_name: str | None) -> subprocess.Popen:
        stdout = stderr = None
        if log_name is not None:
            self.logs.mkdir(parents=True, exist_ok=True)
            f = open(self.logs / log_name, "ab")  # noqa: SIM115 - owned by the child
            stdout = stderr = f
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        return subprocess.Popen(argv, stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL,
                                start_new_session=True, preexec_fn=_die_with_parent, env=env)

    def start_world(self) -> None:
        argv = [sys.executable, "-m", "world", *self._common(), f"--out={self.out}",
                "--listen", self.endpoint, "--speed", repr(self.speed),
                "--start-timeout", "60"]
        if self.lockstep:
            argv.append("--lockstep")
        if not self.plots:
            argv.append("--no-plots")
        if any(f.kind in PROCESS_FAULTS for f in self.sc.faults):
            argv.append("--signalled")  # we apply them (Fleet.apply)
        # its progress and errors go to our terminal
        self.world = self._spawn(argv + self._scenario(), None)

    def start_agent(self, agent_id: str) -> None:
        prof = os.environ.get("ZFLEET_PROFILE_DIR")
        # Profiling on request: where an agent process's time goes (bench/runtime.py).
        py = [sys.executable] + (["-m", "cProfile", "-o", str(Path(prof) / f"{agent_id}.prof")]
                                 if prof else [])
        argv = [*py, "-m", "agent", *self._common(), "--id", agent_id,
                "--connect", self.endpoint, "--speed", repr(self.speed),
                "--world-timeout", "60"] + (["--lockstep"] if self.lockstep else [])
        p = self._spawn(argv + self._scenario(), f"{agent_id}.log")
        self.agents[agent_id] = p
        self.history.setdefault(agent_id, []).append(p.pid)

    def start_all(self) -> None:
        self.start_world()
        for a in self.sc.class_a:
            self.start_agent(a.id)

    def apply(self, kind: str, targets: tuple[str, ...], t: float, at: float) -> None:
        done = []
        for aid in targets:
            p = self.agents.get(aid)
            if p is None:
                continue
            try:
                if kind == "kill":
                    p.send_signal(signal.SIGKILL)
                elif kind == "pause":
                    p.send_signal(signal.SIGSTOP)
                elif kind == "resume":
                    p.send_signal(signal.SIGCONT)
                elif kind == "restart":
                    p.send_signal(signal.SIGKILL)
                    p.wait(5)
                    self.start_agent(aid)
                done.append(aid)
            except (ProcessLookupError, subprocess.TimeoutExpired) as e:
                log.warning("fault %s on %s failed: %s", kind, aid, e)
        if t - at > 2.0 * self.sc.sim.control_period:
            # the world marked the robots at ``at`` (world.safety): say it was late
            log.warning("fault %s on %s applied at %.2f s, %.2f s after its time",
                        kind, ",".join(targets), t, t - at)
        self.applied.append({"at": round(at, 6), "kind": kind, "targets": done,
                             "applied_at": round(t, 6), "by": "launcher"})

    def stop_all(self, grace: float = 5.0) -> None:
        procs = [p for p in (self.world, *self.agents.values()) if p is not None]
        for p in procs:
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGCONT)  # a paused child cannot handle SIGTERM
                    p.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace
        for p in procs:
            try:
                p.wait(max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


class _ClockWatch:
    """The world's simulated time, from its clock key (only when process faults exist)."""

    def __init__(self, fleet: str, endpoint: str) -> None:
        import zenoh

        from protocol import wire

        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.t = -1.0
        self._session = zenoh.open(conf)

        def on_clock(sample: Any) -> None:
            try:
                self.t = wire.decode(sample.payload.to_bytes(), wire.Clock).t
            except wire.WireError:
                pass

        self._sub = self._session.declare_subscriber(wire.clock_key(fleet), on_clock)
        # After the subscriber: a world started --signalled waits for this token before
        # its clock starts, so no fault's time passes before we can see it.
        self._token = self._session.liveliness().declare_token(wire.launcher_alive_key(fleet))

    def close(self) -> None:
        self._token.undeclare()
        self._sub.undeclare()
        self._session.close()


# Decisions per second one core kept up with, agent processes and world together
# (2026-12-25, 2 cores, the default scenario's 16 agents at 20 Hz: --speed 2 missed
# 0.5 % of its periods, 3 missed 7 %, 4 missed 24 % and collided; 30 agents in real
# time 0.01-36 % over past runs). A real-time run asking more than this says so first.
_DECISIONS_PER_CORE = 16 * 20


def overload_warning(n_agents: int, speed: float, period: float, lockstep: bool,
                     cores: int) -> str | None:
    """A warning if ``n_agents`` agent processes deciding every ``period`` s of a
    clock ``speed`` times real time are likely more than ``cores`` cores keep up with."""
    if lockstep or n_agents == 0:
        return None
    rate = n_agents * speed / period  # decisions per wall-clock second
    if rate <= _DECISIONS_PER_CORE * cores:
        return None
    fit = _DECISIONS_PER_CORE * cores * period / n_agents
    return (f"warning: {n_agents} agents deciding every {period:g} s at --speed {speed:g} "
            f"is {rate:.0f} decisions a second, more than {cores} core(s) here are likely "
            f"to keep up with (about {_DECISIONS_PER_CORE * cores}): late controls are held "
            f"and braked, and when everyone is late that is not safe. --lockstep is exact "
            f"and never late; in real time, --speed {max(fit, 0.1):.1g} or less")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))  # what this process may use (taskset, cgroups)
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def run_fleet(args: argparse.Namespace) -> int:
    from world.cli import default_out, prepare_out, print_advisories
    from world.faults import expand

    sc = load_scenario(args.scenario, args.overrides)  # ScenarioError → exit 2 in main()
    print_advisories(sc)
    out = args.out or default_out(sc.name, "run")
    for folder in (out, out / "logs"):
        bad = prepare_out(folder)
        if bad:
            where = "" if folder == out else f"{folder}: "
            print(f"error: --out {out}: {where}{bad}", file=sys.stderr)
            return 2
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    fleet = Fleet(sc, args.scenario, args.overrides, out, speed=args.speed,
                  lockstep=args.lockstep, endpoint=endpoint, plots=not args.no_plots,
                  verbose=args.verbose)
    events = [e for e in expand(sc.faults) if e.kind in PROCESS_FAULTS]
    stopping: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        stopping.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    clock: _ClockWatch | None = None
    try:
        print(f"zfleet run: {sc.name}: 1 world + {len(sc.class_a)} agent processes on "
              f"{endpoint}, logs in {fleet.logs}", file=sys.stderr)
        warn = overload_warning(len(sc.class_a), args.speed, sc.sim.control_period,
                                args.lockstep, _cores())
        if warn:
            print(warn, file=sys.stderr)
        fleet.start_all()
        if events:
            clock = _ClockWatch(sc.net.fleet, endpoint)
        nxt = 0
        while fleet.world.poll() is None and not stopping:
            if clock is not None:
                while nxt < len(events) and clock.t >= events[nxt].at - 1e-9:
                    ev = events[nxt]
                    fleet.apply(ev.kind, ev.targets, clock.t, ev.at)
                    nxt += 1
            time.sleep(0.01)
        code = fleet.world.poll()
    finally:
        if clock is not None:
            clock.close()
        fleet.stop_all()
        for s, h in old.items():
            signal.signal(s, h)
    if stopping:
        # interfaces.md: 0 only for a run that completed, 2 bad input, 1 anything else
        print(f"zfleet run: stopped by {signal.Signals(stopping[0]).name}; every child "
              "process has been ended", file=sys.stderr)
        return 1
    summary_path = out / "summary.json"
    if code != 0 or not summary_path.exists():
        print(f"zfleet run: the world process exited with {code}", file=sys.stderr)
        return 2 if code == 2 else 1
    summary = json.loads(summary_path.read_text())
    summary["faults"] = sorted(summary.get("faults", []) + fleet.applied,
                               key=lambda f: (f["at"], f["kind"]))
    summary["processes"] = {"agents": {a: pids for a, pids in fleet.history.items()},
                            "world": fleet.world.pid}
    try:
        # whole or not at all: the world's summary.json stays if this cannot be written
        tmp = summary_path.with_name("summary.json.tmp")
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
        os.replace(tmp, summary_path)
    except OSError as e:
        print(json.dumps(summary, indent=2))
        print(f"error: --out {out}: cannot write the merged summary: {e} (it is above)",
              file=sys.stderr)
        return 1
    # The world process, whose output is ours, has already printed the outcome.
    return 0


def add_commands(sub: Any) -> None:
    """Register run, agent and world on the zfleet command line."""
    from agent.net import speed_factor
    from agent.process import add_agent_args, run_agent
    from world.process import add_world_args, run_world

    p = sub.add_parser("run", help="the real thing: a world process and one process per agent")
    p.add_argument("scenario", nargs="?", default=None,
                   help="TOML file or bundled scenario name (default: paper-20-classB)")
    p.add_argument("--out", type=Path, default=None, help="output folder")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field; repeatable")
    p.add_argument("--speed", type=speed_factor, default=1.0,
                   help="simulated seconds per wall-clock second (default 1)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance only when every agent has answered: reproducible runs")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=run_fleet)

    p = sub.add_parser("agent", help="one agent process (what compose files and hosts run)")
    add_agent_args(p)
    p.set_defaults(func=run_agent)

    p = sub.add_parser("world", help="the world process alone")
    add_world_args(p)
    p.set_defaults(func=run_world)

    try:
        from world import compose
    except ImportError:  # pragma: no cover - during bring-up only
        return
    compose.add_command(sub)

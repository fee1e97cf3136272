"""Multi-host for real, on one machine: network namespaces joined by veth links.

Every run builds its own set of Linux network namespaces (names carry a prefix,
this pytest process's pid and a random suffix, so parallel or crashed runs
never collide)::

    <p>-sw   a switch: bridge ``br0`` plus one veth end per host (no address)
    <p>-r    the Zenoh router            eth0 10.77.0.1/24
    <p>-w    the world (client mode)     eth0 10.77.0.2/24
    <p>-a01  one namespace per agent     eth0 10.77.0.11/24, .12, ...

Each veth pair is created directly between the switch namespace and the host
namespace (``ip -n SW link add ... peer name eth0 netns HOST``): nothing is
ever created in, or changed on, the machine's own namespace, and every
address lives inside the namespaces we made. Processes run inside with
``ip netns exec`` (which execs in place: the ``Popen`` pid is the process's).

Impairments are nftables rules in an agent's own namespace, on its ``eth0``,
both directions (hooks ``input`` and ``output``): random loss with
``numgen random mod 100 < N drop``, a partition with a plain ``drop`` that is
removed again to heal. A fixture finalizer kills every process we started (by
pid, SIGTERM then SIGKILL) and deletes every namespace, which also deletes the
veths, the bridge and the nftables tables in them, on success and on failure.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
SUBNET = "10.77.0"  # /24, only ever configured inside our namespaces
ROUTER_IP = f"{SUBNET}.1"
WORLD_IP = f"{SUBNET}.2"
PORT = 7447
ROUTER_EP = f"tcp/{ROUTER_IP}:{PORT}"
PREFIX = "zfn"
CMD_TIMEOUT = 15.0  # every ip/nft call

# Zenoh tuning for fast failure detection and quick re-dialling (every key here is
# checked against zenoh.Config.insert_json5 by test_zenoh_tuning_is_accepted):
# lease 2 s (keep-alive every 0.5 s), re-dial from 200 ms backing off to 1 s, and
# clients that neither give up on the first failed dial nor on a lost router.
ZENOH_TUNING = [
    "transport/link/tx/lease:2000",
    "transport/link/tx/keep_alive:4",
    "connect/retry:{period_init_ms:200,period_max_ms:1000,period_increase_factor:2}",
    "connect/exit_on_failure:false",
    "connect/timeout_ms:-1",
]

ENV = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
# Zenoh's own log in the captured outputs: e.g. ZFLEET_NETNS_RUST_LOG=info to see
# transports open, close and re-dial. Default: errors only.
if os.environ.get("ZFLEET_NETNS_RUST_LOG"):
    ENV["RUST_LOG"] = os.environ["ZFLEET_NETNS_RUST_LOG"]


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/netns" in str(item.fspath):
            item.add_marker(pytest.mark.netns)


# ------------------------------------------------------------------ small helpers
def sh(*argv: str, check: bool = True, timeout: float = CMD_TIMEOUT,
       stdin: str | None = None) -> subprocess.CompletedProcess:
    """Run a command (never through a shell), bounded in time."""
    r = subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout,
                       input=stdin)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({r.returncode}): "
                           f"{r.stderr.strip() or r.stdout.strip()}")
    return r


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_for(pred, timeout: float, what: str, interval: float = 0.05):
    """Poll ``pred`` until it returns something truthy; fail after ``timeout``."""
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() >= end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ------------------------------------------------------------------ availability
_UNAVAILABLE: list[str | None] = []


def netns_unavailable() -> str | None:
    """Why namespaces cannot be built here (None when they can). Probed once."""
    if _UNAVAILABLE:
        return _UNAVAILABLE[0]
    reason = _probe()
    _UNAVAILABLE.append(reason)
    return reason


def _probe() -> str | None:
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_SYS_ADMIN/CAP_NET_ADMIN); run as root"
    for tool in ("ip", "nft"):
        if shutil.which(tool) is None:
            return (f"`{tool}` not found (apt-get install "
                    f"{'iproute2' if tool == 'ip' else 'nftables'}, or `make netns-deps`)")
    a = f"{PREFIX}-probe-{os.getpid()}-{secrets.token_hex(3)}"
    b = a + "b"
    try:
        for ns in (a, b):
            r = sh("ip", "netns", "add", ns, check=False)
            if r.returncode != 0:
                return f"`ip netns add` fails here: {r.stderr.strip()}"
        r = sh("ip", "-n", a, "link", "add", "v0", "type", "veth", "peer", "name", "eth0",
               "netns", b, check=False)
        if r.returncode != 0:
            return f"cannot create a veth pair between namespaces: {r.stderr.strip()}"
        r = sh("ip", "netns", "exec", b, "nft", "add", "table", "inet", "probe", check=False)
        if r.returncode != 0:
            return f"nftables does not work inside a namespace: {r.stderr.strip()}"
    except (OSError, subprocess.SubprocessError) as e:
        return f"cannot probe network namespaces: {e}"
    finally:
        for ns in (a, b):
            sh("ip", "netns", "del", ns, check=False)
    return None


def sweep_stale() -> None:
    """Delete namespaces left by an earlier run of ours whose pytest is gone
    (e.g. it was SIGKILLed before its finalizers ran). Only our own prefix."""
    r = sh("ip", "netns", "list", check=False)
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = re.match(rf"^{PREFIX}-(?:probe-)?(\d+)-", name)
        if m and not _pid_alive(int(m.group(1))):
            sh("ip", "netns", "del", name, check=False)


# ------------------------------------------------------------------ the fabric
@dataclass
class Host:
    name: str  # short role: r, w, a01, ...
    ns: str  # namespace name
    ip: str
    port: str  # the veth end on the switch


@dataclass
class Proc:
    role: str
    ns: str
    argv: list[str]
    log: Path
    popen: subprocess.Popen
    t_start: float = field(default_factory=time.monotonic)
    t_exit: float | None = None  # set by Fleet's watcher

    @property
    def pid(self) -> int:
        return self.popen.pid

    def text(self) -> str:
        try:
            return self.log.read_text(errors="replace")
        except OSError:
            return ""


@dataclass
class Fabric:
    """Namespaces, links, processes and impairments of one test."""

    tag: str
    logdir: Path
    hosts: dict[str, Host] = field(default_factory=dict)
    procs: list[Proc] = field(default_factory=list)
    created: list[str] = field(default_factory=list)

    @property
    def switch(self) -> str:
        return f"{self.tag}-sw"

    # -- topology ------------------------------------------------------------------------
    def _netns_add(self, ns: str) -> None:
        sh("ip", "netns", "add", ns)
        self.created.append(ns)
        sh("ip", "-n", ns, "link", "set", "lo", "up")

    def build(self, roles: list[tuple[str, str]]) -> None:
        """``roles``: (short name, address) for every host on the switch."""
        sw = self.switch
        self._netns_add(sw)
        sh("ip", "-n", sw, "link", "add", "br0", "type", "bridge")
        sh("ip", "-n", sw, "link", "set", "br0", "up")
        for k, (name, ip) in enumerate(roles):
            ns = f"{self.tag}-{name}"
            port = f"p{k}"
            self._netns_add(ns)
            # Only IPv4 on 10.77.0.0/24: no IPv6 autoconf chatter on the links.
            sh("ip", "netns", "exec", ns, "sysctl", "-q", "-w",
               "net.ipv6.conf.all.disable_ipv6=1", check=False)
            sh("ip", "-n", sw, "link", "add", port, "type", "veth", "peer", "name", "eth0",
               "netns", ns)
            sh("ip", "-n", sw, "link", "set", port, "master", "br0")
            sh("ip", "-n", sw, "link", "set", port, "up")
            sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", "eth0")
            sh("ip", "-n", ns, "link", "set", "eth0", "up")
            self.hosts[name] = Host(name, ns, ip, port)

    def ns(self, name: str) -> str:
        return self.hosts[name].ns

    def reachable(self, src: str, ip: str, port: int = PORT, timeout: float = 10.0) -> None:
        """Wait until a TCP connection from ``src`` to ``ip:port`` succeeds (over the
        bridge: ARP, links up, a listener there). No ping needed."""
        probe = ("import socket,sys; socket.create_connection((sys.argv[1], int(sys.argv[2])),"
                 " timeout=1).close()")
        wait_for(lambda: sh("ip", "netns", "exec", self.ns(src), PY, "-c", probe, ip,
                            str(port), check=False).returncode == 0,
                 timeout, f"{src} to reach {ip}:{port}", interval=0.2)

    def link_stats(self, name: str) -> dict[str, int]:
        """Packets and bytes on the host's eth0, as its own kernel counted them."""
        r = sh("ip", "-n", self.ns(name), "-s", "-j", "link", "show", "dev", "eth0")
        st = json.loads(r.stdout)[0]["stats64"]
        return {"rx_packets": st["rx"]["packets"], "tx_packets": st["tx"]["packets"],
                "rx_bytes": st["rx"]["bytes"], "tx_bytes": st["tx"]["bytes"]}

    # -- processes -------------------------------------------------------------------------
    def spawn(self, name: str, argv: list[str], role: str | None = None) -> Proc:
        ns = self.ns(name)
        role = role or name
        n = sum(1 for p in self.procs if p.role == role)
        log = self.logdir / (f"{role}.log" if n == 0 else f"{role}.{n}.log")
        with open(log, "w") as fh:
            popen = subprocess.Popen(["ip", "netns", "exec", ns, *argv], stdout=fh,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     cwd=REPO, env=ENV, start_new_session=True)
        proc = Proc(role, ns, argv, log, popen)
        self.procs.append(proc)
        return proc

    def pids_in(self, name: str) -> set[int]:
        r = sh("ip", "netns", "pids", self.ns(name))
        return {int(x) for x in r.stdout.split()}

    @staticmethod
    def stop(proc: Proc, sig: int = signal.SIGTERM, timeout: float = 10.0) -> None:
        """Signal one process we started (by pid) and reap it; SIGKILL if it lingers."""
        if proc.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.popen.send_signal(sig)
            try:
                proc.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    proc.popen.kill()
                proc.popen.wait(timeout=10)

    # -- impairments (nftables, inside the host's own namespace) ---------------------------
    def _nft(self, name: str, script: str) -> str:
        return sh("ip", "netns", "exec", self.ns(name), "nft", "-f", "-", stdin=script).stdout

    def _table(self, name: str, table: str, rule: str) -> None:
        self._nft(name, f"""
table inet {table} {{
  chain in {{ type filter hook input priority -10; policy accept;
    iifname "eth0" {rule}
  }}
  chain out {{ type filter hook output priority -10; policy accept;
    oifname "eth0" {rule}
  }}
}}
""")

    def add_loss(self, name: str, percent: int) -> None:
        """Random loss on every packet in and out of ``name``'s eth0."""
        assert 0 < percent < 100
        self._table(name, "zf_loss", f"counter numgen random mod 100 < {percent} counter drop")

    def partition(self, name: str) -> None:
        """Drop everything in and out of ``name``'s eth0 (until ``heal``)."""
        self._table(name, "zf_part", "counter drop")

    def heal(self, name: str) -> None:
        sh("ip", "netns", "exec", self.ns(name), "nft", "delete", "table", "inet", "zf_part")

    def counters(self, name: str, table: str) -> dict[str, list[int]]:
        """Packet counters per chain of one of our tables: [matched, dropped]."""
        r = sh("ip", "netns", "exec", self.ns(name), "nft", "-j", "list", "table", "inet",
               table)
        out: dict[str, list[int]] = {}
        for item in json.loads(r.stdout)["nftables"]:
            rule = item.get("rule")
            if not rule:
                continue
            out[rule["chain"]] = [e["counter"]["packets"] for e in rule["expr"]
                                  if "counter" in e]
        return out

    # -- teardown ----------------------------------------------------------------------------
    def teardown(self) -> list[str]:
        problems = []
        for proc in reversed(self.procs):
            try:
                self.stop(proc, timeout=5.0)
            except Exception as e:  # keep tearing down
                problems.append(f"stopping {proc.role} ({proc.pid}): {e}")
        for ns in reversed(self.created):
            r = sh("ip", "netns", "del", ns, check=False)
            if r.returncode != 0:
                problems.append(f"ip netns del {ns}: {r.stderr.strip()}")
        return problems


# ------------------------------------------------------------------ the fleet on top
SCENARIO = '''
name = "netns-crossing"
[sim]
duration = {duration}
control_period = 0.05
[[agents]]
id = "a01"
class = "A"
start = [-3.0, 0.1, 0.0]
goal = [3.0, 0.0]
[[agents]]
id = "a02"
class = "A"
start = [3.0, -0.1, 3.1416]
goal = [-3.0, 0.0]
[[agents]]
id = "a03"
class = "A"
start = [0.1, -3.0, 1.5708]
goal = [0.0, 3.0]
[[agents]]
id = "a04"
class = "A"
start = [-0.1, 3.0, -1.5708]
goal = [0.0, -3.0]
[[agents]]
id = "b01"
class = "B"
start = [-4.0, -4.0, 0.7854]
speed = 0.3
'''
AGENTS = ["a01", "a02", "a03", "a04"]


@dataclass
class Fleet:
    """Router, world and agents of the crossing scenario, each in its namespace."""

    fab: Fabric
    scenario: Path
    out: Path
    speed: float = 3.0
    world_extra: list[str] = field(default_factory=list)
    router: Proc | None = None
    world: Proc | None = None
    agents: dict[str, Proc] = field(default_factory=dict)
    t_run: float | None = None  # monotonic time the world saw every agent

    def zenoh_flags(self) -> list[str]:
        flags = ["-m", "client", "-e", ROUTER_EP]
        for item in ZENOH_TUNING:
            flags += ["--cfg", item]
        return flags

    def start_router(self, timeout: float = 15.0) -> Proc:
        n_before = sum(1 for p in self.fab.procs if p.role == "router")
        self.router = self.fab.spawn("r", [PY, "-m", "deploy.router", "-l", ROUTER_EP,
                                           *[a for c in ZENOH_TUNING[:2] for a in ("--cfg", c)]],
                                     role="router")
        proc = self.router
        wait_for(lambda: " up" in proc.text() or proc.popen.poll() is not None, timeout,
                 f"router #{n_before + 1} to come up")
        assert proc.popen.poll() is None, f"router exited: {proc.text()}"
        return proc

    def start(self, router: bool = True) -> None:
        if router:
            self.start_router()
        self.world = self.fab.spawn("w", [
            PY, "-m", "world", str(self.scenario), "-v", "--out", str(self.out), "--no-plots",
            "--speed", str(self.speed), "--start-timeout", "40", *self.world_extra,
            *self.zenoh_flags()], role="world")
        for aid in AGENTS:
            self.agents[aid] = self.fab.spawn(aid, [
                PY, "-m", "agent", str(self.scenario), "--id", aid, "-v",
                "--world-timeout", "40", "--speed", str(self.speed), *self.zenoh_flags()])

    def wait_running(self, timeout: float = 45.0) -> float:
        """Until the world has seen every agent (its run clock starts then)."""
        world = self.world
        assert world is not None
        wait_for(lambda: "agents present" in world.text() or world.popen.poll() is not None,
                 timeout, "the world to see every agent")
        assert world.popen.poll() is None, f"world exited early:\n{self.logs()}"
        self.t_run = time.monotonic()
        return self.t_run

    def assert_in_namespaces(self) -> None:
        """Each process really is inside its own namespace, and nowhere else."""
        assert self.router is not None and self.world is not None
        placed = {"r": self.router, "w": self.world, **self.agents}
        for name, proc in placed.items():
            assert proc.popen.poll() is None, f"{proc.role} not running:\n{proc.text()}"
            assert proc.pid in self.fab.pids_in(name), (proc.role, proc.pid)
            for other in placed:
                if other != name:
                    assert proc.pid not in self.fab.pids_in(other), (proc.role, other)
            own = os.stat(f"/proc/{proc.pid}/ns/net").st_ino
            assert own != os.stat("/proc/self/ns/net").st_ino, proc.role
            assert own == os.stat(f"/run/netns/{self.fab.ns(name)}").st_ino, proc.role

    def restart_router(self, down: float = 1.0, sig: int = signal.SIGKILL) -> float:
        """Kill the router process, wait ``down`` seconds, start a new one.
        Returns the wall-clock outage (kill to new router up)."""
        assert self.router is not None
        t0 = time.monotonic()
        self.fab.stop(self.router, sig=sig)
        time.sleep(down)
        self.start_router()
        return time.monotonic() - t0

    def wait_done(self, timeout: float = 60.0) -> dict:
        """Until the world exits; then every agent must exit too. Returns summary.json."""
        assert self.world is not None
        try:
            rc = self.world.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"world still running after {timeout:g} s:\n{self.logs()}")\
                from None
        assert rc == 0, f"world exited {rc}:\n{self.logs()}"
        for aid, proc in self.agents.items():
            try:
                proc.popen.wait(timeout=15)
            except subprocess.TimeoutExpired:
                raise AssertionError(f"agent {aid} did not exit after the run:\n"
                                     f"{proc.text()}") from None
        return json.loads((self.out / "summary.json").read_text())

    def logs(self, tail: int = 40) -> str:
        parts = []
        for p in self.fab.procs:
            lines = p.text().splitlines()[-tail:]
            parts.append(f"--- {p.role} (pid {p.pid}, rc {p.popen.poll()}) {p.log}\n"
                         + "\n".join(lines))
        return "\n".join(parts)


def check_summary(s: dict) -> None:
    """What every multi-host run must show."""
    assert s["mode"] == "run"
    assert s["agents"]["A"] == len(AGENTS)
    assert s["collisions"] == 0, s
    assert s["violations"] == 0, s.get("violation_pairs")
    assert s["converged"] == s["agents"]["A"], (s["converged"], s.get("per_agent"),
                                                s.get("stalled"))
    assert s["messages"]["sent"] > 0 and s["messages"]["delivered"] > 0, s["messages"]
    assert sorted(s["agents_seen"]) == AGENTS


def figures(s: dict) -> dict:
    """The numbers docs/multihost.md reports for a run."""
    m, rt = s["messages"], s["runtime"]
    return {"min_AA": s["min_distance"]["AA"], "time_to_converge": s["time_to_converge"],
            "sent": m["sent"], "delivered": m["delivered"], "dropped": m["dropped"],
            "age_p50": m["age_p50"], "age_p99": m["age_p99"],
            "control_steps": rt["control_steps"], "deadline_misses": rt["deadline_misses"],
            "agent_deadline_misses": s.get("agent_deadline_misses"),
            "wall_time": rt["wall_time"]}


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def netns_ok() -> None:
    reason = netns_unavailable()
    if reason:
        pytest.skip(f"netns tests skipped: {reason}")
    sweep_stale()


@pytest.fixture
def fabric(netns_ok, tmp_path: Path):
    """The namespaces of one test: switch, router, world and one per agent."""
    tag = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(3)}"
    logdir = tmp_path / "logs"
    logdir.mkdir()
    fab = Fabric(tag, logdir)
    try:
        fab.build([("r", ROUTER_IP), ("w", WORLD_IP),
                   *[(aid, f"{SUBNET}.{11 + k}") for k, aid in enumerate(AGENTS)]])
        yield fab
    finally:
        problems = fab.teardown()
        left = [ns for ns in fab.created
                if ns in sh("ip", "netns", "list", check=False).stdout.split()]
        assert not problems and not left, (problems, left)


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    p = tmp_path / "crossing.toml"
    p.write_text(SCENARIO.format(duration=45.0))
    return p


@pytest.fixture
def fleet(fabric: Fabric, scenario: Path, tmp_path: Path, record_property):
    f = Fleet(fabric, scenario, tmp_path / "out")
    yield f
    record_property("logs", str(fabric.logdir))

"""The netns harness: multi-host for real, on one machine (namespaces, veth links,
a bridge, nftables impairments, processes inside with ``ip netns exec``).

Imported as ``netns_harness`` by conftest.py and the tests alike (pytest puts
this folder on sys.path), so the exception classes the xfail marks name are the
ones the harness raises.

Every test builds its own Linux network namespaces; their names carry a prefix,
this pytest process's pid and a random suffix, so parallel or crashed runs
never collide::

    <tag>-sw    the switch: bridge br0 and one veth end (p0, p1, ...) per host, no address
    <tag>-r     the Zenoh router             eth0 10.77.0.1/24
    <tag>-w     the world (client mode)      eth0 10.77.0.2/24
    <tag>-a01   one namespace per agent      eth0 10.77.0.11/24, .12, .13, .14

Each veth pair is created straight between the switch namespace and the host
namespace (``ip -n SW link add pK type veth peer name eth0 netns HOST``), so
nothing is created in, or changed on, the machine's own namespace, and every
address lives inside namespaces we made: traffic cannot leave them (there is
no route out, no forwarding, no NAT). Processes run inside with
``ip netns exec`` (which execs in place: the ``Popen`` pid is the process).

Impairments are nftables tables: random loss (``numgen random mod 100 < N
drop``) and partitions (``drop``, whose table is deleted again to heal), each a
``bridge`` table on the switch matching the agent's port both ways, so neither
end knows of a lost packet (LOSS_AT; "host" puts them in the agent's own
``input`` and ``output`` hooks instead, on its ``eth0``). The router is
restarted by killing its process (by pid) and starting a new one. The fixture
finalizer stops every process we started (by pid: SIGTERM, then SIGKILL) and
only then deletes every namespace, which deletes the veths, the bridge and the
nftables tables with them, on success and on failure alike.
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
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from tests.support.scenarios import four_way

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
SUBNET = "10.77.0"  # a /24 configured only inside our namespaces
ROUTER_IP = f"{SUBNET}.1"
WORLD_IP = f"{SUBNET}.2"
PORT = 7447
ROUTER_EP = f"tcp/{ROUTER_IP}:{PORT}"
PREFIX = "zfn"
CMD_TIMEOUT = 15.0  # every ip / nft / ss call
LEASE_MS = 2000
# TCP's minimum retransmission timeout on every host's route (Linux default 200 ms,
# 4 control periods): on a lossy LAN with sub-millisecond RTT a lost segment would
# otherwise stall a stream that long. docs/deploy.md recommends the same setting.
RTO_MIN = os.environ.get("ZFLEET_NETNS_RTO_MIN", "10ms")
# Thin-stream TCP in every namespace (docs/deploy.md, "Lossy links"): no delayed ACKs
# on the route (an ACK held 40 ms inflates the RTT samples the timeout is set from),
# linear instead of exponential timeouts for the first 6 retransmissions of a stream
# with under 4 segments in flight, and no backoff past 1 s (Linux 6.15+; refused
# quietly before). Under 20 % loss each way a retransmission gets through and is
# acknowledged only 64 % of the time, and the default doubling turned chains of losses
# into stalls of up to 22 s (tcp_loss.py: with these about 3 s, 4.2 s the most seen,
# and 3-8x fewer messages over 1 s late on average). In the 20 % test (loss on the
# switch) periods missed went from 15-21 % to 11-14 %, the longest stall no shorter
# (docs/multihost.md, 2026-12-24).
# ZFLEET_NETNS_THIN=0 leaves the kernel's defaults.
THIN = os.environ.get("ZFLEET_NETNS_THIN", "1").lower() not in ("0", "false", "no", "off")
# Where loss and partitions drop packets by default: "link" (on the switch: neither
# end knows of a loss) or "host" (the agent's own hooks, where its outgoing losses
# are local errors its TCP sees; the only model until 2026-12-24). Fabric._impair.
LOSS_AT = os.environ.get("ZFLEET_NETNS_LOSS_AT", "link")
if LOSS_AT not in ("link", "host"):
    raise ValueError(f"ZFLEET_NETNS_LOSS_AT must be 'link' or 'host', not {LOSS_AT!r}")
THIN_SYSCTLS = ("net.ipv4.tcp_thin_linear_timeouts=1", "net.ipv4.tcp_rto_max_ms=1000")

# Zenoh tuning for fast failure detection and quick re-dialling, passed as --cfg
# to router, world and agents (test_zenoh_tuning_is_accepted checks every key
# with zenoh.Config.insert_json5): a 2 s lease with a keep-alive every 0.5 s;
# re-dial the router from 200 ms, backing off to 1 s; never give up dialling.
# (`connect/retry/period_init_ms` alone is refused as an unknown key: the
# `retry` object has to be inserted whole.)
ZENOH_TUNING = [
    f"transport/link/tx/lease:{LEASE_MS}",
    "transport/link/tx/keep_alive:4",
    "connect/retry:{period_init_ms:200,period_max_ms:1000,period_increase_factor:2}",
    "connect/exit_on_failure:false",
    "connect/timeout_ms:-1",
]

# Zenoh's own log in the captured outputs: by default the few lines that say when
# a transport opens or closes (and why: "expired after 2000 milliseconds") and
# every re-dial; ZFLEET_NETNS_RUST_LOG overrides (e.g. "debug").
RUST_LOG = ("error,zenoh::net::runtime::orchestrator=debug,"
            "zenoh_transport::unicast::universal=debug,zenoh_transport::unicast::manager=debug")
ENV = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO), NO_COLOR="1",
           RUST_LOG=os.environ.get("ZFLEET_NETNS_RUST_LOG", RUST_LOG))
ANSI = re.compile(r"\x1b\[[0-9;]*m")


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
_PROBED: list[str | None] = []


def netns_unavailable() -> str | None:
    """Why namespaces cannot be built here, or None when they can (probed once)."""
    if not _PROBED:
        _PROBED.append(_probe())
    return _PROBED[0]


def _probe() -> str | None:
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "creating network namespaces needs root (CAP_SYS_ADMIN + CAP_NET_ADMIN)"
    for tool, pkg in (("ip", "iproute2"), ("nft", "nftables"), ("ss", "iproute2")):
        if shutil.which(tool) is None:
            return f"`{tool}` not found (apt-get install {pkg}, or `make netns-deps`)"
    a = f"{PREFIX}-probe-{os.getpid()}-{secrets.token_hex(3)}"
    b = a + "b"
    made = []
    try:
        for ns in (a, b):
            r = sh("ip", "netns", "add", ns, check=False)
            if r.returncode != 0:
                return f"`ip netns add` fails here: {r.stderr.strip()}"
            made.append(ns)
        r = sh("ip", "-n", a, "link", "add", "v0", "type", "veth", "peer", "name", "eth0",
               "netns", b, check=False)
        if r.returncode != 0:
            return f"cannot create a veth pair between namespaces: {r.stderr.strip()}"
        for family in ("inet", "bridge"):  # the hosts' tables, and the switch's
            r = sh("ip", "netns", "exec", b, "nft", "add", "table", family, "probe",
                   check=False)
            if r.returncode != 0:
                return (f"nftables ({family} family) does not work inside a namespace: "
                        f"{r.stderr.strip()}")
    except (OSError, subprocess.SubprocessError) as e:
        return f"cannot probe network namespaces: {e}"
    finally:
        for ns in made:
            sh("ip", "netns", "del", ns, check=False)
    return None


def sweep_stale() -> None:
    """Delete namespaces an earlier run of ours left behind because its pytest
    died before its finalizers ran (SIGKILL). Only our prefix, only dead pids;
    the processes still inside such a namespace were started by that run: they
    are killed by pid first, as the finalizer would have."""
    for line in sh("ip", "netns", "list", check=False).stdout.splitlines():
        name = (line.split() or [""])[0]
        m = re.match(rf"^{PREFIX}-(?:probe-)?(\d+)-", name)
        if m and not _pid_alive(int(m.group(1))):
            r = sh("ip", "netns", "pids", name, check=False)
            for pid in r.stdout.split():
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            sh("ip", "netns", "del", name, check=False)


# ------------------------------------------------------------------ the fabric
@dataclass
class Host:
    name: str  # short role: r, w, a01, ...
    ns: str  # namespace name
    ip: str
    port: str  # its veth end on the switch


@dataclass
class Proc:
    role: str
    ns: str
    argv: list[str]
    log: Path
    popen: subprocess.Popen
    t_start: float = field(default_factory=time.monotonic)
    t_exit: float | None = None  # noted by Fleet's watcher

    @property
    def pid(self) -> int:
        return self.popen.pid

    def text(self) -> str:
        try:
            return ANSI.sub("", self.log.read_text(errors="replace"))
        except OSError:
            return ""

    def grep(self, pattern: str, limit: int = 12, width: int = 240) -> list[str]:
        rx = re.compile(pattern)
        return [ln[:width] for ln in self.text().splitlines() if rx.search(ln)][-limit:]


@dataclass
class Fabric:
    """The namespaces, links, processes and impairments of one test."""

    tag: str
    logdir: Path
    hosts: dict[str, Host] = field(default_factory=dict)
    procs: list[Proc] = field(default_factory=list)
    created: list[str] = field(default_factory=list)
    # (name, "loss" | "part") -> (namespace, nft family, table) of that impairment
    _tables: dict[tuple[str, str], tuple[str, str, str]] = field(default_factory=dict)

    @property
    def switch(self) -> str:
        return f"{self.tag}-sw"

    # -- topology --------------------------------------------------------------------------
    def _netns_add(self, ns: str) -> None:
        sh("ip", "netns", "add", ns)
        self.created.append(ns)
        sh("ip", "-n", ns, "link", "set", "lo", "up")

    def build(self, roles: list[tuple[str, str]]) -> None:
        """One switch namespace with a bridge, and a host namespace per (name, address)."""
        sw = self.switch
        self._netns_add(sw)
        sh("ip", "-n", sw, "link", "add", "br0", "type", "bridge")
        sh("ip", "-n", sw, "link", "set", "br0", "up")
        for k, (name, ip) in enumerate(roles):
            ns = f"{self.tag}-{name}"
            port = f"p{k}"
            self._netns_add(ns)
            # IPv4 on 10.77.0.0/24 only: no IPv6 autoconfiguration chatter on the links.
            sh("ip", "netns", "exec", ns, "sysctl", "-q", "-w",
               "net.ipv6.conf.all.disable_ipv6=1", check=False)
            sh("ip", "-n", sw, "link", "add", port, "type", "veth", "peer", "name", "eth0",
               "netns", ns)
            sh("ip", "-n", sw, "link", "set", port, "master", "br0")
            sh("ip", "-n", sw, "link", "set", port, "up")
            sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", "eth0")
            sh("ip", "-n", ns, "link", "set", "eth0", "up")
            route = ["rto_min", RTO_MIN] if RTO_MIN else []
            if THIN:
                route += ["quickack", "1"]
                for kv in THIN_SYSCTLS:
                    # tcp_rto_max_ms is refused before Linux 6.15: that one may fail
                    sh("ip", "netns", "exec", ns, "sysctl", "-q", "-w", kv,
                       check="rto_max" not in kv)
            if route:
                sh("ip", "-n", ns, "route", "replace", f"{SUBNET}.0/24", "dev", "eth0",
                   "proto", "kernel", "scope", "link", "src", ip, *route)
            self.hosts[name] = Host(name, ns, ip, port)

    def ns(self, name: str) -> str:
        return self.hosts[name].ns

    def reachable(self, src: str, ip: str, port: int = PORT, timeout: float = 10.0) -> None:
        """Wait until ``src`` opens a TCP connection to ``ip:port`` across the bridge."""
        probe = ("import socket,sys; socket.create_connection((sys.argv[1], int(sys.argv[2])),"
                 " timeout=1).close()")
        wait_for(lambda: sh("ip", "netns", "exec", self.ns(src), PY, "-c", probe, ip,
                            str(port), check=False).returncode == 0,
                 timeout, f"{src} to reach {ip}:{port}", interval=0.2)

    def link_stats(self, name: str) -> dict[str, int]:
        """Packets and bytes through the host's eth0, as its own kernel counted them."""
        r = sh("ip", "-n", self.ns(name), "-s", "-j", "link", "show", "dev", "eth0")
        st = json.loads(r.stdout)[0]["stats64"]
        return {"rx_packets": st["rx"]["packets"], "tx_packets": st["tx"]["packets"],
                "rx_bytes": st["rx"]["bytes"], "tx_bytes": st["tx"]["bytes"]}

    def router_peers(self) -> dict[str, frozenset[tuple[int, int]]]:
        """Established TCP connections on the router's port: peer address -> its
        connections, each (peer port, the router-side socket's inode). The inode tells a
        new connection from the old one: a client that re-dials may be given the same
        source port again (seen: a01 re-dialled a restarted router from the port it had
        before). A set, as a stale socket may still be listed beside the new one."""
        r = sh("ip", "netns", "exec", self.ns("r"), "ss", "-tnHe", "state", "established",
               "( sport = :7447 )")
        out: dict[str, set[tuple[int, int]]] = {}
        for line in r.stdout.splitlines():
            fields = line.split()
            ip, _, port = fields[3].rpartition(":")
            ino = next((int(f[4:]) for f in fields if f.startswith("ino:")), 0)
            out.setdefault(ip, set()).add((int(port), ino))
        return {ip: frozenset(c) for ip, c in out.items()}

    # -- processes ---------------------------------------------------------------------------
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
        return {int(x) for x in sh("ip", "netns", "pids", self.ns(name)).stdout.split()}

    @staticmethod
    def stop(proc: Proc, sig: int = signal.SIGTERM, timeout: float = 10.0) -> None:
        """Signal one process we started (by its pid) and reap it; SIGKILL if it lingers."""
        if proc.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.popen.send_signal(sig)
            try:
                proc.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    proc.popen.kill()
                proc.popen.wait(timeout=10)
        if proc.t_exit is None:
            proc.t_exit = time.monotonic()

    # -- impairments: nftables on the switch or in the host's own namespace ------------------
    def _impair(self, name: str, kind: str, rule: str, at: str | None) -> None:
        """One nftables table applying ``rule`` to everything into and out of
        ``name`` (chains "in" and "out", as seen from ``name``).

        ``at`` (default LOSS_AT): "link" puts it on the switch, matching ``name``'s
        port, so a packet is lost on the wire and neither end knows until its own
        timer says so, as on a radio (IPv4 only, as in "host": ARP, which TCP's traffic
        keeps confirmed, would otherwise fail on its own at high loss and make the
        counters ambiguous). "host" puts it in ``name``'s own input and
        output hooks, where a drop on the way out is an error ``name``'s TCP sees:
        the segment goes again with the next write, so that direction is delayed
        but never really lost (docs/multihost.md, "Where the loss is")."""
        at = at or LOSS_AT
        table = f"zf_{kind}"
        if (name, kind) in self._tables:
            raise RuntimeError(f"{name} already has a {kind} impairment")
        # a partition sees every packet before the loss table does (lower runs first)
        prio = -20 if kind == "part" else -10
        if at == "host":
            ns, family, script = self.ns(name), "inet", f"""
table inet {table} {{
  chain in {{ type filter hook input priority {prio}; policy accept;
    iifname "eth0" {rule}
  }}
  chain out {{ type filter hook output priority {prio}; policy accept;
    oifname "eth0" {rule}
  }}
}}
"""
        elif at == "link":
            port = self.hosts[name].port
            table = f"{table}_{port}"
            ns, family, script = self.switch, "bridge", f"""
table bridge {table} {{
  chain in {{ type filter hook forward priority {prio}; policy accept;
    oifname "{port}" ether type ip {rule}
  }}
  chain out {{ type filter hook forward priority {prio}; policy accept;
    iifname "{port}" ether type ip {rule}
  }}
}}
"""
        else:
            raise ValueError(f"impairment at must be 'link' or 'host', not {at!r}")
        sh("ip", "netns", "exec", ns, "nft", "-f", "-", stdin=script)
        self._tables[(name, kind)] = (ns, family, table)

    def add_loss(self, name: str, percent: int, at: str | None = None) -> None:
        """Drop ``percent`` % of packets, at random, both ways on ``name``'s link
        (``at``: see _impair)."""
        assert 0 < percent < 100
        self._impair(name, "loss", f"counter numgen random mod 100 < {percent} counter drop",
                     at)

    def partition(self, name: str, at: str | None = None) -> None:
        """Drop everything into and out of ``name``, until ``heal``."""
        self._impair(name, "part", "counter drop", at)

    def heal(self, name: str) -> None:
        ns, family, table = self._tables[(name, "part")]
        sh("ip", "netns", "exec", ns, "nft", "delete", "table", family, table)
        del self._tables[(name, "part")]

    def counters(self, name: str, kind: str) -> dict[str, list[int]]:
        """Packet counters of ``name``'s impairment ``kind`` ("loss", "part"), per
        chain ("in", "out"), in rule order."""
        return self._counters(*self._tables[(name, kind)])

    def _counters(self, ns: str, family: str, table: str) -> dict[str, list[int]]:
        r = sh("ip", "netns", "exec", ns, "nft", "-j", "list", "table", family, table)
        out: dict[str, list[int]] = {}
        for item in json.loads(r.stdout)["nftables"]:
            rule = item.get("rule")
            if rule:
                out[rule["chain"]] = [e["counter"]["packets"] for e in rule["expr"]
                                      if "counter" in e]
        return out

    # -- teardown ------------------------------------------------------------------------------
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
# Staggered by 1 m: with all four agents meeting at the centre at once, a stretch of
# late or braked controls (20 % loss; a router restart) left them circling each other,
# a livelock of the near-symmetric meeting (docs/multihost.md). These tests are about
# the links, not that meeting.
SCENARIO = four_way("netns-crossing", "{duration}", stagger=1.0)  # str.format later
AGENTS = ["a01", "a02", "a03", "a04"]
CLASS_B = {"b01"}
D_M = 0.8  # the scenario's minimum separation (protocol default)
SPEED = float(os.environ.get("ZFLEET_NETNS_SPEED", "3.0"))


class KnownRuntimeIssue(AssertionError):
    """A failure of the runtime itself (not of the harness) that we diagnosed;
    tests that hit one are marked ``xfail(raises=...)`` with the precise cause."""


class AgentLeftRun(KnownRuntimeIssue):
    """An agent process ended while the world was still running."""


class BrakedAgentHit(KnownRuntimeIssue):
    """Class-B ran into class-A robots while most control periods were missed
    (the world brakes a robot whose control is late), no class-A pair too close."""


class StalledAgentHit(KnownRuntimeIssue):
    """Class-B ran into a class-A robot that the world had braked because its controls
    stalled past its plan (summary "brakes" holds the breach), the robot standing."""


def braked_at(s: dict, a_id: str, t: float, sample: float = 0.05) -> bool:
    """Did the world have ``a_id`` braked for want of a control over the whole sample
    [t − ``sample``, t] before simulated time ``t`` (the trajectory's spacing, over which
    first_breach measures its speed)? Then its standing still was the brake's, not its
    own decision's."""
    eps = 1e-6
    return any(t0 - eps <= t - sample and t <= t1 + eps
               for t0, t1 in (s.get("brakes") or {}).get(a_id, []))


@dataclass
class Fleet:
    """Router, world and agents of the crossing scenario, each in its own namespace."""

    fab: Fabric
    scenario: Path
    out: Path
    speed: float = SPEED
    router: Proc | None = None
    world: Proc | None = None
    agents: dict[str, Proc] = field(default_factory=dict)
    t_run: float | None = None  # when the world saw every agent (its clock starts)
    events: dict[str, float] = field(default_factory=dict)  # name -> monotonic time
    # agents a test cut off between its "partitioned" and "healed" marks: the world
    # gets no control from them and brakes their robots
    cut: set[str] = field(default_factory=set)
    _stop: threading.Event = field(default_factory=threading.Event)
    _watcher: threading.Thread | None = None

    # -- process bookkeeping ---------------------------------------------------------------
    def _sweep(self) -> None:
        for p in list(self.fab.procs):
            if p.t_exit is None and p.popen.poll() is not None:
                p.t_exit = time.monotonic()

    def _watch(self) -> None:
        while not self._stop.wait(0.05):
            self._sweep()

    def close(self) -> None:
        self._stop.set()
        if self._watcher is not None:
            self._watcher.join(timeout=5)
        self._sweep()

    def mark(self, event: str) -> None:
        self.events[event] = time.monotonic()

    def braked_by_cut(self, a_id: str, t_sim: float) -> bool:
        """Was ``a_id`` cut off at simulated time ``t_sim``, between the partition and
        a period after the heal (its first control back)?"""
        t0, t1 = self.events.get("partitioned"), self.events.get("healed")
        if a_id not in self.cut or t0 is None or t1 is None or self.t_run is None:
            return False
        return (t0 - self.t_run) * self.speed <= t_sim <= (t1 - self.t_run) * self.speed + 0.1

    def rel(self, t: float | None) -> float | None:
        """A monotonic time as wall seconds since the run started."""
        return None if t is None or self.t_run is None else round(t - self.t_run, 2)

    # -- starting ---------------------------------------------------------------------------
    @staticmethod
    def zenoh_flags() -> list[str]:
        flags = ["-m", "client", "-e", ROUTER_EP]
        for item in ZENOH_TUNING:
            flags += ["--cfg", item]
        return flags

    def start_router(self, timeout: float = 15.0) -> Proc:
        k = sum(1 for p in self.fab.procs if p.role == "router")
        lease = [a for c in ZENOH_TUNING[:2] for a in ("--cfg", c)]
        proc = self.fab.spawn("r", [PY, "-m", "deploy.router", "-l", ROUTER_EP, *lease],
                              role="router")
        self.router = proc
        wait_for(lambda: " up" in proc.text() or proc.popen.poll() is not None, timeout,
                 f"router #{k + 1} to come up")
        assert proc.popen.poll() is None, f"router exited:\n{proc.text()}"
        return proc

    def start(self, router: bool = True) -> None:
        if self._watcher is None:
            self._watcher = threading.Thread(target=self._watch, name="netns-watch",
                                             daemon=True)
            self._watcher.start()
        if router:
            self.start_router()
        self.world = self.fab.spawn("w", [
            PY, "-m", "world", str(self.scenario), "-v", "--out", str(self.out), "--no-plots",
            "--speed", str(self.speed), "--start-timeout", "40", *self.zenoh_flags()],
            role="world")
        for aid in AGENTS:
            self.agents[aid] = self.fab.spawn(aid, [
                PY, "-m", "agent", str(self.scenario), "--id", aid, "-v",
                "--world-timeout", "40", "--speed", str(self.speed), *self.zenoh_flags()])

    def wait_running(self, timeout: float = 45.0) -> float:
        """Until the world has seen every agent (the run's clock starts then)."""
        world = self.world
        assert world is not None
        wait_for(lambda: "agents present" in world.text() or world.popen.poll() is not None,
                 timeout, "the world to see every agent")
        assert world.popen.poll() is None, f"world exited early:\n{self.logs()}"
        self.t_run = time.monotonic()
        return self.t_run

    def sleep_until(self, wall: float) -> None:
        """Sleep until ``wall`` seconds into the run (the world clock is ``speed``× that)."""
        assert self.t_run is not None
        time.sleep(max(0.0, self.t_run + wall - time.monotonic()))

    # -- checks while running -----------------------------------------------------------------
    def assert_in_namespaces(self) -> None:
        """Each process is in its own namespace (per `ip netns pids`), in no other,
        and not in the namespace pytest runs in."""
        assert self.router is not None and self.world is not None
        placed = {"r": self.router, "w": self.world, **self.agents}
        pids = {name: self.fab.pids_in(name) for name in placed}
        for name, proc in placed.items():
            assert proc.popen.poll() is None, f"{proc.role} not running:\n{proc.text()}"
            assert proc.pid in pids[name], (proc.role, proc.pid, pids[name])
            assert all(proc.pid not in pids[o] for o in placed if o != name), proc.role
            own = os.stat(f"/proc/{proc.pid}/ns/net").st_ino
            assert own == os.stat(f"/run/netns/{self.fab.ns(name)}").st_ino, proc.role
            assert own != os.stat("/proc/self/ns/net").st_ino, proc.role
        peers = self.fab.router_peers()
        assert set(peers) == {self.fab.hosts[n].ip for n in ("w", *AGENTS)}, peers

    def restart_router(self, down: float = 1.0, sig: int = signal.SIGKILL) -> float:
        """Kill the router process (by pid), wait ``down`` s, start a new one.
        Returns kill-to-new-router-up, in wall seconds."""
        assert self.router is not None
        self.mark("router_killed")
        self.fab.stop(self.router, sig=sig)
        time.sleep(down)
        self.start_router()
        self.mark("router_up")
        return self.events["router_up"] - self.events["router_killed"]

    def wait_reconnected(self, names: list[str], since: float, timeout: float = 10.0,
                         old: dict[str, frozenset[tuple[int, int]]] | None = None
                         ) -> dict[str, float]:
        """Until every host in ``names`` has an established connection to the router
        (a new one, if ``old`` gives the previous connections). Returns, per host, the
        seconds from ``since`` to when it was first seen. An agent whose process has
        ended meanwhile raises AgentLeftRun at once."""
        want = {self.fab.hosts[n].ip: n for n in names}
        seen: dict[str, float] = {}
        end = time.monotonic() + timeout
        while len(seen) < len(want):
            peers = self.fab.router_peers()
            now = time.monotonic()
            for ip, conns in peers.items():
                n = want.get(ip)
                if n and n not in seen and (old is None or conns - old.get(ip, frozenset())):
                    seen[n] = round(now - since, 2)
            self._sweep()
            gone = [n for n in names if n in self.agents and self.agents[n].t_exit]
            if gone:
                raise self.left_run_error()
            if now >= end:
                raise AssertionError(f"not reconnected after {timeout:g} s: "
                                     f"{sorted(set(names) - set(seen))}\n{self.logs()}")
            time.sleep(0.1)
        return seen

    # -- the end --------------------------------------------------------------------------------
    def wait_done(self, timeout: float = 90.0) -> dict:
        """Until the world exits (0); then every agent must exit too. Returns summary.json."""
        assert self.world is not None
        try:
            rc = self.world.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"world still running after {timeout:g} s:\n{self.logs()}")\
                from None
        self._sweep()
        assert rc == 0, f"world exited {rc}:\n{self.logs()}"
        for aid, proc in self.agents.items():
            try:
                proc.popen.wait(timeout=15)
            except subprocess.TimeoutExpired:
                raise AssertionError(f"agent {aid} still running 15 s after the world "
                                     f"ended:\n{proc.text()[-3000:]}") from None
        return json.loads((self.out / "summary.json").read_text())

    def left_early(self) -> dict[str, float | None]:
        """Agents whose process ended while the world was still running (≥ 1 s before
        its end), with when: wall seconds into the run."""
        assert self.world is not None
        self._sweep()
        end = self.world.t_exit or time.monotonic()
        return {aid: self.rel(p.t_exit) for aid, p in self.agents.items()
                if p.t_exit is not None and p.t_exit < end - 1.0}

    def left_run_error(self) -> AgentLeftRun:
        self._sweep()
        lines = []
        for aid, p in self.agents.items():
            if p.t_exit is None:
                continue
            ev = ", ".join(f"{k} at {self.rel(t)} s" for k, t in self.events.items())
            lines.append(f"agent {aid} (pid {p.pid}) exited rc={p.popen.poll()} at "
                         f"{self.rel(p.t_exit)} s into the run ({ev}); zenoh says:")
            lines += ["    " + ln for ln in p.grep(
                r"expired|Closing transport|close session|Try to connect|Unable to connect|"
                r"Successfully connected|error|Traceback", limit=8)]
        return AgentLeftRun(
            "agents exited while the world was still running: the agent treats the "
            "DELETE of the world's liveliness token as the end of the run (agent/process.py, "
            "on_world -> world_gone), and a client sees that DELETE whenever it loses its "
            "router (restart, or its link's lease expiring), although Zenoh re-dials:\n"
            + "\n".join(lines))

    def logs(self, tail: int = 30) -> str:
        parts = []
        for p in self.fab.procs:
            lines = p.text().splitlines()[-tail:]
            parts.append(f"--- {p.role} (pid {p.pid}, rc {p.popen.poll()}) {p.log}\n"
                         + "\n".join(ln[:300] for ln in lines))
        return "\n".join(parts)


def _speed(a: str, pos: dict, prev: dict | None, dt: float) -> float:
    if prev is None or a not in prev or dt <= 0:
        return 0.0
    dx, dy = pos[a][0] - prev[a][0], pos[a][1] - prev[a][1]
    return round((dx * dx + dy * dy) ** 0.5 / dt, 2)


def first_breach(out: Path) -> tuple[float, str, float, float] | None:
    """From trajectory.csv: the first time two bodies (not both class-B) came
    closer than d_m, the pair, and how fast each of the two was moving then
    (m/s over the previous sample)."""
    import csv

    rows: dict[float, dict[str, tuple[float, float]]] = {}
    with open(out / "trajectory.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(float(r["t"]), {})[r["id"]] = (float(r["x"]), float(r["y"]))
    prev: dict[str, tuple[float, float]] | None = None
    t_prev = 0.0
    for t in sorted(rows):
        pos = rows[t]
        ids = sorted(pos)
        for k, i in enumerate(ids):
            for j in ids[k + 1:]:
                if i in CLASS_B and j in CLASS_B:
                    continue
                (xi, yi), (xj, yj) = pos[i], pos[j]
                if (xi - xj) ** 2 + (yi - yj) ** 2 < D_M ** 2:
                    return (t, f"{i}-{j}", _speed(i, pos, prev, t - t_prev),
                            _speed(j, pos, prev, t - t_prev))
        prev, t_prev = pos, t
    return None


def check_run(fleet: Fleet, s: dict) -> None:
    """What every multi-host run must show, after the known runtime issues
    (each raised as its own exception, so an xfail can name exactly one)."""
    if fleet.left_early():
        raise fleet.left_run_error()
    periods = len(AGENTS) * round(s["duration"] / 0.05)
    miss = s["runtime"]["deadline_misses"] / periods
    if s["collisions"] or s["violations"]:
        breach = first_breach(fleet.out)
        if breach and set(breach[1].split("-")) & CLASS_B:
            t, pair, va, vb = breach
            a_id = next(x for x in pair.split("-") if x not in CLASS_B)
            v_a = va if pair.startswith(a_id) else vb
            if v_a == 0.0 and fleet.braked_by_cut(a_id, t):
                # Cut off, the robot is blind and its controls do not arrive: the world
                # brakes it where it is, and the class-B, which never yields, can drive
                # into it. Nothing on the robot's side can act (docs/multihost.md).
                raise BrakedAgentHit(
                    f"first breach of d_m: {pair} at t={t:g} s, {a_id} standing still, "
                    f"braked by the world while cut off by the test's partition; all "
                    f"pairs: {s.get('violation_pairs')} (min AA {s['min_distance']['AA']} m)")
            if v_a == 0.0 and braked_at(s, a_id, t):
                # Its controls stalled past the plan (TCP's retransmission backoff
                # under loss): the world brakes it where it is, and the class-B drives
                # into it (docs/multihost.md, "Contingency plans").
                raise StalledAgentHit(
                    f"first breach of d_m: {pair} at t={t:g} s, {a_id} standing still, "
                    f"braked by the world: its controls stalled past its plan (brakes "
                    f"{s['brakes'][a_id]}; late_controls {s.get('late_controls')}); all "
                    f"pairs: {s.get('violation_pairs')} (min AA {s['min_distance']['AA']} m)")
        if breach and miss > 0.25 and set(breach[1].split("-")) & CLASS_B:
            raise BrakedAgentHit(
                f"first breach of d_m: {pair} at t={t:g} s with {a_id} moving at "
                f"{v_a} m/s, while {miss:.0%} of the control periods missed their deadline "
                f"(deadline_misses {s['runtime']['deadline_misses']} of {periods}; age_p99 "
                f"{s['messages']['age_p99']} s): a robot whose control is late is braked by "
                f"the world and the class-B, which never yields, drives into it. All pairs: "
                f"{s.get('violation_pairs')} (class-A pairs after the hit are its knock-on: "
                f"min AA {s['min_distance']['AA']} m)")
    check_summary(s)


def check_summary(s: dict) -> None:
    assert s["mode"] == "run"
    assert s["agents"]["A"] == len(AGENTS)
    assert s["collisions"] == 0, (s["collisions"], s.get("violation_pairs"))
    assert s["violations"] == 0, s.get("violation_pairs")
    assert s["converged"] == s["agents"]["A"], (s["converged"], s.get("per_agent"),
                                                s.get("stalled"))
    assert s["messages"]["sent"] > 0 and s["messages"]["delivered"] > 0, s["messages"]
    assert sorted(s["agents_seen"]) == AGENTS


def figures(s: dict) -> dict:
    """The numbers docs/multihost.md reports for a run."""
    m, rt = s["messages"], s["runtime"]
    periods = len(AGENTS) * round(s["duration"] / 0.05)
    return {"collisions": s["collisions"], "violations": s["violations"],
            "converged": s["converged"], "min_AA": s["min_distance"]["AA"],
            "min_AB": s["min_distance"]["AB"], "time_to_converge": s["time_to_converge"],
            "sent": m["sent"], "delivered": m["delivered"], "age_p50": m["age_p50"],
            "age_p99": m["age_p99"], "deadline_misses": rt["deadline_misses"],
            "miss_fraction": round(rt["deadline_misses"] / periods, 3),
            "agent_deadline_misses": s.get("agent_deadline_misses"),
            # what the robots did in the missed periods: played the plan, held, braked
            "late_controls": s.get("late_controls"),
            "wall_time": rt["wall_time"],
            # the harness settings the docs' tables compare
            "loss_at": LOSS_AT, "thin_tcp": THIN, "rto_min": RTO_MIN}

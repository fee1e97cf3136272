"""The secure profile for real: certificates from ``deploy.secure.certs``, configs
from ``deploy.secure.profile``, a router subprocess (``python -m deploy.router``)
on a free TLS port of 127.0.0.1, and Zenoh sessions holding one identity each.

Every wait is bounded; every process and session is ended by its fixture.
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
FLEET = "zfleet"
P = f"{FLEET}/@v1"  # every key of protocol.wire starts here
AGENTS = ("a01", "a02", "a03")
# Three class-A agents swapping places across the origin; 30 simulated seconds.
SCENARIO = """
name = "secure-small"
[sim]
duration = 30.0
control_period = 0.05
[[agents]]
id = "a01"
class = "A"
start = [-2.5, 0.1, 0.0]
goal = [2.5, 0.0]
[[agents]]
id = "a02"
class = "A"
start = [2.5, -0.1, 3.1416]
goal = [-2.5, 0.0]
[[agents]]
id = "a03"
class = "A"
start = [0.1, -2.5, 1.5708]
goal = [0.0, 2.5]
"""
ENV = dict(os.environ, PYTHONUNBUFFERED="1", RUST_LOG=os.environ.get("RUST_LOG", "error"))
# Refusal tests must fail at once, not retry for the configs' 30 s.
FAIL_FAST = {"connect/timeout_ms": 0, "connect/exit_on_failure": True}  # one attempt
SETTLE = 0.6  # s, for declarations to propagate through the router
QUIET = 1.0  # s, how long a "nothing arrives" check listens after its positive control


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/secure" in str(item.fspath):
            item.add_marker(pytest.mark.secure)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return pred()


@dataclass
class Profile:
    """One generated profile: certs, configs, the endpoint, the scenario file."""

    root: Path
    certs: Path
    conf: Path
    scenario: Path
    endpoint: str
    rogue: Path  # a second CA with its own "a01" certificate
    passwords: dict[str, str] = field(default_factory=dict)

    def config(self, name: str, **overrides: Any):
        """``name``'s generated client config, with ``KEY=value`` overrides."""
        import zenoh

        c = zenoh.Config.from_file(str(self.conf / f"{name}.json5"))
        for k, v in overrides.items():
            c.insert_json5(k, json.dumps(v))
        return c


def make_profile(root: Path) -> Profile:
    from deploy.secure import certs, profile
    from protocol.scenario import load_scenario

    root.mkdir(parents=True, exist_ok=True)
    sc_file = root / "secure-small.toml"
    sc_file.write_text(SCENARIO)
    sc = load_scenario(str(sc_file))
    assert tuple(a.id for a in sc.class_a) == AGENTS and sc.net.fleet == FLEET
    certs.generate(root / "certs", AGENTS)
    rogue = root / "rogue"
    rogue.mkdir()
    ca = certs.make_ca(rogue, cn="not the fleet's CA")
    certs.issue(rogue, "a01", "a01", ca)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    written = profile.generate(sc, root / "certs", root / "conf", listen=endpoint,
                               connect=endpoint)
    profile.check(written.values())
    return Profile(root, root / "certs", root / "conf", sc_file, endpoint, rogue,
                   profile.load_credentials(written["credentials"]))


class Router:
    """``python -m deploy.router -c router.json5`` as a subprocess."""

    def __init__(self, config: Path, log: Path) -> None:
        self.log_path = log
        self._log = open(log, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "deploy.router", "-c", str(config)], cwd=ROOT, env=ENV,
            stdout=subprocess.PIPE, stderr=self._log, stdin=subprocess.DEVNULL)
        line = _readline(self.proc, 20.0)
        if " up" not in line:
            self.stop()
            raise RuntimeError(f"router did not start: {line!r}\n{self.log()}")

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-4000:]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self.proc.stdout:
            self.proc.stdout.close()
        self._log.close()


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    end = time.monotonic() + timeout
    buf = b""
    fd = proc.stdout.fileno()
    while time.monotonic() < end and not buf.endswith(b"\n"):
        r, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
        if not r:
            break
        chunk = os.read(fd, 1)
        if not chunk:
            break
        buf += chunk
    return buf.decode(errors="replace")


@pytest.fixture(scope="module")
def prof(tmp_path_factory) -> Profile:
    return make_profile(tmp_path_factory.mktemp("secure"))


@pytest.fixture(scope="module")
def router(prof: Profile) -> Iterator[Router]:
    r = Router(prof.conf / "router.json5", prof.root / "router.log")
    try:
        yield r
    finally:
        r.stop()


class Recorder:
    """Thread-safe (key, kind) log for subscriber callbacks."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.items: list[tuple[str, str]] = []

    def cb(self, tag: str) -> Callable[[Any], None]:
        def on(sample: Any) -> None:
            with self._lock:
                self.items.append((tag, str(sample.key_expr)))
        return on

    def get(self, tag: str | None = None) -> list[str]:
        with self._lock:
            return [k for t, k in self.items if tag is None or t == tag]


@pytest.fixture
def sessions() -> Iterator[Callable[[Any], Any]]:
    """``open(config)`` → a Zenoh session closed at teardown."""
    import zenoh

    opened: list[Any] = []

    def open_(conf: Any) -> Any:
        s = zenoh.open(conf)
        opened.append(s)
        return s

    try:
        yield open_
    finally:
        for s in reversed(opened):
            try:
                s.close()
            except Exception:
                pass

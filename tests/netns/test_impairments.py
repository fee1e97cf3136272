"""The harness's impairments themselves, without a fleet: UDP echoes between an
agent's namespace and the router's, through loss and a partition, in both
placements (on the switch, the default, and in the agent's own hooks)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from netns_harness import ROUTER_IP

ECHO = """
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("{ip}", 9000))
print("up", flush=True)
while True:
    data, peer = s.recvfrom(64)
    s.sendto(data, peer)
"""

PROBE = """
import json, socket, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.settimeout(0.01)
got = eperm = 0
for k in range({n}):
    try:
        s.sendto(b"x", ("{ip}", 9000))
    except PermissionError:  # dropped in our own output hook: the sender is told
        eperm += 1
        continue
    t = time.monotonic() + 0.01
    while time.monotonic() < t:
        try:
            s.recvfrom(64)
            got += 1
        except TimeoutError:
            break
print(json.dumps([got, eperm]))
"""


@pytest.fixture
def echo(fabric):
    p = subprocess.Popen(["ip", "netns", "exec", fabric.ns("r"), sys.executable, "-c",
                          ECHO.format(ip=ROUTER_IP)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "up"
        yield fabric
    finally:
        p.kill()
        p.wait(timeout=5)


def _probe(fab, name: str, n: int) -> tuple[int, int]:
    """Send ``n`` datagrams to the router's echo: (echoes received, sends refused)."""
    r = subprocess.run(["ip", "netns", "exec", fab.ns(name), sys.executable, "-c",
                        PROBE.format(ip=ROUTER_IP, n=n)], capture_output=True, text=True,
                       timeout=60, check=True)
    got, eperm = json.loads(r.stdout)
    return got, eperm


@pytest.mark.parametrize("at", ["link", "host"])
def test_loss_and_partition_do_what_they_say(echo, at):
    fab = echo
    assert _probe(fab, "a01", 20) == (20, 0)  # a clean link echoes everything
    fab.add_loss("a01", 50, at=at)
    got, eperm = _probe(fab, "a01", 400)
    seen = fab.counters("a01", "loss")
    # 400 out, each dropped with p = 0.5; the echoes of those that passed, likewise
    # (on the switch ARP passes the same rules: a few packets either way)
    (n_out, d_out), (n_in, d_in) = seen["out"], seen["in"]
    assert n_out >= 400 and 0.38 < d_out / n_out < 0.62, seen
    assert abs(n_in - (n_out - d_out)) <= 10 and 0.38 < d_in / n_in < 0.62, seen
    assert 50 < got and abs(got - (n_in - d_in)) <= 10, (got, seen)
    # in its own hook the sender is told of every drop; on the wire, of none
    assert eperm == (d_out if at == "host" else 0), (eperm, seen)
    assert _probe(fab, "a02", 20) == (20, 0)  # the other agents' links are untouched
    fab.partition("a01", at=at)
    assert _probe(fab, "a01", 20)[0] == 0
    blocked = fab.counters("a01", "part")
    # [packets dropped]: it runs before the loss table, so it sees all 20
    assert blocked["out"][0] >= 20, blocked
    with pytest.raises(RuntimeError, match="already has a part impairment"):
        fab.partition("a01", at=at)
    ns, family, table = fab._tables[("a01", "part")]
    fab.heal("a01")
    time.sleep(0.05)
    assert _probe(fab, "a01", 50)[0] > 0  # healed (the loss is still on)
    listed = subprocess.run(["ip", "netns", "exec", ns, "nft", "list", "table", family,
                             table], capture_output=True, text=True)
    assert listed.returncode != 0, listed.stdout  # healing deleted the table


def test_an_unknown_placement_is_refused(fabric):
    with pytest.raises(ValueError, match="at must be 'link' or 'host', not 'air'"):
        fabric.add_loss("a01", 10, at="air")

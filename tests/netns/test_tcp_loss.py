"""tcp_loss.py, the TCP measurement behind the harness's thin-stream settings, run
briefly for real (namespaces, veth, nftables), so the tool docs/multihost.md quotes
keeps working."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).with_name("tcp_loss.py")
# thin-stream as the harness sets it; tcp_rto_max_ms only from Linux 6.15 on
THIN = "quickack+thin+rtomax" if Path("/proc/sys/net/ipv4/tcp_rto_max_ms").exists() \
    else "quickack+thin"


def _run(*args: str) -> subprocess.CompletedProcess:
    # longer than the tool's own bound (its --seconds + 180 s), so that it cleans up
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True,
                          text=True, timeout=300)


@pytest.fixture
def no_leftovers():
    yield
    for ns in ("zfl-tcp-a", "zfl-tcp-b"):
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


@pytest.mark.parametrize("drop_at", ["client", "receivers"])
def test_tcp_loss_measures_both_directions(netns_ok, no_leftovers, drop_at):
    r = _run("--seconds", "2", "--streams", "2", "--loss", "20", "--drop-at", drop_at,
             "--variant", THIN)
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    assert {row["direction"] for row in rows} == {"to client", "to server"}
    for row in rows:
        # every message arrives (TCP delays, never loses), each is timed
        assert row["received"] == row["expected"] == 2 * 40, (row, r.stderr)
        assert row["drop_at"] == drop_at and row["variant"] == THIN
        assert 0 <= row["p50"] <= row["p90"] <= row["p99"] <= row["p999"] <= row["max"]
        assert row["late_over_1s"] <= row["late_over_40ms"] <= row["received"]
    # and the namespaces are gone
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert "zfl-tcp-" not in listed


def test_tcp_loss_refuses_an_unknown_variant():
    r = _run("--variant", "thin+bogus")
    assert r.returncode == 2
    assert "--variant: unknown ['bogus']" in r.stderr

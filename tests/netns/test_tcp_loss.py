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


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("drop_at", ["client", "receivers"])
def test_tcp_loss_measures_both_directions(netns_ok, drop_at):
    r = _run("--seconds", "2", "--streams", "2", "--loss", "20", "--drop-at", drop_at,
             "--variant", "quickack+thin+rtomax")
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    assert {row["direction"] for row in rows} == {"to client", "to server"}
    for row in rows:
        # every message arrives (TCP delays, never loses), each is timed
        assert row["received"] == row["expected"] == 2 * 40, row
        assert row["drop_at"] == drop_at and row["variant"] == "quickack+thin+rtomax"
        assert 0 <= row["p50"] <= row["p90"] <= row["p99"] <= row["p999"] <= row["max"]
        assert row["late_over_1s"] <= row["late_over_40ms"] <= row["received"]
    # and the namespaces are gone
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert "zfl-tcp-" not in listed


def test_tcp_loss_refuses_an_unknown_variant():
    r = _run("--variant", "thin+bogus")
    assert r.returncode == 2
    assert "--variant: unknown ['bogus']" in r.stderr

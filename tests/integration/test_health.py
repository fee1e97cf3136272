"""`zfleet health`, the compose files' health probe, against real Zenoh sessions on
127.0.0.1. (It waits on the wall clock for liveliness tokens, so it runs at normal
priority with the other real-time tests, not in tests/unit: tests/suite.sh.)"""

from __future__ import annotations

import json
from pathlib import Path

from tests.integration.conftest import free_port
from world.cli import main

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def test_health_probe_sees_liveliness_tokens(capsys):
    import zenoh

    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    probe = ["health", "--fleet", "hc-test", "-e", ep, "--timeout", "3"]
    with zenoh.open(conf) as s:
        token = s.liveliness().declare_token("hc-test/@v1/alive/a01")
        try:
            assert main([*probe, "--id", "a01"]) == 0
            assert main([*probe, "--id", "a02"]) == 1
            assert main([*probe, "--world"]) == 1
            world = s.liveliness().declare_token("hc-test/@v1/world/alive")
            assert main([*probe, "--world"]) == 0
            world.undeclare()
            assert main([*probe, "--id", "Not-An-Id"]) == 2
        finally:
            token.undeclare()
    err = capsys.readouterr().err
    assert "no liveliness token hc-test/@v1/alive/a02" in err


def test_health_probe_fails_within_its_timeout_without_a_router():
    import time

    ep = f"tcp/127.0.0.1:{free_port()}"  # nobody listens here
    t0 = time.monotonic()
    rc = main(["health", "--fleet", "hc-test", "--id", "a01", "-c",
               str(DEPLOY / "zenoh" / "agent.json5"), "-e", ep, "--timeout", "1"])
    assert rc == 1
    assert time.monotonic() - t0 < 10

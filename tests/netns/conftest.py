"""Fixtures for the multi-host tests: see netns_harness.py for how it works."""

from __future__ import annotations

import os
import secrets
from pathlib import Path

import pytest
from netns_harness import (
    AGENTS,
    PREFIX,
    ROUTER_IP,
    SCENARIO,
    SUBNET,
    WORLD_IP,
    Fabric,
    Fleet,
    netns_unavailable,
    sh,
    sweep_stale,
)


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/netns" in str(item.fspath):
            item.add_marker(pytest.mark.netns)


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def netns_ok() -> None:
    reason = netns_unavailable()
    if reason:
        pytest.skip(f"netns tests skipped: {reason}")
    sweep_stale()


@pytest.fixture
def fabric(netns_ok, tmp_path: Path):
    """The namespaces of one test: switch, router, world and one per agent, torn
    down (processes first, then namespaces) however the test ends."""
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
        listed = sh("ip", "netns", "list", check=False).stdout.split()
        left = [ns for ns in fab.created if ns in listed]
        assert not problems and not left, (problems, left)


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    p = tmp_path / "crossing.toml"
    p.write_text(SCENARIO.format(duration=60.0))
    return p


@pytest.fixture
def fleet(fabric: Fabric, scenario: Path, tmp_path: Path):
    f = Fleet(fabric, scenario, tmp_path / "out")
    try:
        yield f
    finally:
        f.close()

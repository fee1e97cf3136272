"""The console scripts as subprocesses, as users run them."""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

import pytest

from tests.support.scenarios import four_way

ZFLEET = shutil.which("zfleet", path=str(Path(sys.executable).parent)) or "zfleet"


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/e2e" in str(item.fspath):
            item.add_marker(pytest.mark.e2e)


def children_of(pid: int) -> dict[int, str]:
    """Direct children of ``pid`` with their command lines (from /proc)."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_gone(pids, timeout: float = 10.0) -> list[int]:
    end = time.monotonic() + timeout
    left = list(pids)
    while left and time.monotonic() < end:
        left = [p for p in left if alive(p)]
        time.sleep(0.05)
    return left


@pytest.fixture
def small_scenario(tmp_path: Path) -> Path:
    """Four class-A agents swapping places while a class-B crosses, 45 s."""
    p = tmp_path / "small.toml"
    # Staggered: with all four reaching the centre at once, the near-symmetric
    # meeting resolved slowly enough, when controls were late at --speed 5, that
    # an agent was still 0.11 m from its goal at 45 s (docs/multihost.md).
    p.write_text(four_way("small", 45.0, stagger=1.0))
    return p


ENV = dict(os.environ, PYTHONUNBUFFERED="1")

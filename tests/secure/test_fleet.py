"""The fleet still runs in the secure profile: the world and three agents as
TLS clients of the ACL'd router (their generated configs, nothing else), and
the run is safe and complete."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from tests.secure.conftest import AGENTS, ENV, ROOT

pytestmark = pytest.mark.secure


def _stop(procs, grace: float = 5.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    end = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(max(0.05, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


@pytest.mark.parametrize("pacing", [["--lockstep"], ["--speed", "3"]], ids=["lockstep", "speed3"])
def test_fleet_runs_through_the_secure_router(prof, router, tmp_path, pacing):
    out = tmp_path / "out"
    logs = tmp_path / "logs"
    logs.mkdir()
    speed = pacing[1] if pacing[0] == "--speed" else "1"
    procs: list[subprocess.Popen] = []

    def spawn(name: str, argv: list[str]) -> subprocess.Popen:
        f = open(logs / f"{name}.log", "wb")  # noqa: SIM115 - the child owns it
        p = subprocess.Popen([sys.executable, *argv], cwd=ROOT, env=ENV, stdout=f, stderr=f,
                             stdin=subprocess.DEVNULL)
        f.close()
        procs.append(p)
        return p

    def logs_text() -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}"
                         for p in sorted(logs.iterdir())) + f"\n--- router\n{router.log()}"

    try:
        world = spawn("world", ["-m", "world", str(prof.scenario), "--out", str(out),
                                *pacing, "--no-plots", "--start-timeout", "40",
                                "-c", str(prof.conf / "world.json5")])
        for a in AGENTS:
            spawn(a, ["-m", "agent", str(prof.scenario), "--id", a, "--speed", speed,
                      "--world-timeout", "40", "-c", str(prof.conf / f"{a}.json5")])
        try:
            rc = world.wait(120)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the world did not finish within 120 s\n{logs_text()}")
        assert rc == 0, logs_text()
        # The world's token goes with it: every agent ends on its own, exit 0.
        for p in procs[1:]:
            try:
                assert p.wait(20) == 0, logs_text()
            except subprocess.TimeoutExpired:
                pytest.fail(f"an agent outlived the world\n{logs_text()}")
    finally:
        _stop(procs)
    s = json.loads((out / "summary.json").read_text())
    assert s["collisions"] == 0 and s["violations"] == 0, s
    assert s["converged"] == len(AGENTS), s
    assert s["agents_seen"] == sorted(AGENTS)
    # States crossed the ACL both ways (agent -> world on tx, world -> agent on rx),
    # and the controls came back: the run was driven by the agents, over TLS.
    assert s["messages"]["sent"] > 0 and s["relayed"] > 0
    assert s["runtime"]["control_steps"] > 0
    if pacing == ["--lockstep"]:
        assert s["messages"]["rejected"] == 0

"""zfleet run: one OS process per class-A agent, safe, converging, reproducible
in lock-step, and leaving nothing running whatever happens to it."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest

from tests.e2e.conftest import ENV, ZFLEET, alive, children_of, wait_gone


def _start(*args):
    return subprocess.Popen([ZFLEET, "run", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)


def _fleet_pids(launcher: subprocess.Popen, n_agents: int, timeout: float = 30.0):
    """Wait until the launcher has its world and every agent process."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        kids = children_of(launcher.pid)
        agents = {p: c for p, c in kids.items() if " -m agent " in c}
        worlds = {p: c for p, c in kids.items() if " -m world " in c}
        if len(agents) == n_agents and len(worlds) == 1:
            return agents, worlds
        time.sleep(0.05)
    raise AssertionError(f"fleet did not start: {children_of(launcher.pid)}")


def test_run_has_one_process_per_agent_is_safe_and_leaves_nothing(small_scenario, tmp_path):
    out = tmp_path / "out"
    # 55 s, not the fixture's 45: idle, the last agent arrives at 38-39 s; in a loaded
    # CI run its late controls left one 0.02 m tolerance short at 45 s
    p = _start(str(small_scenario), "--speed", "5", "--set", "sim.duration=55",
               "--out", str(out))
    agents, worlds = _fleet_pids(p, 4)
    ids = sorted(c.split("--id ")[1].split()[0] for c in agents.values())
    assert ids == ["a01", "a02", "a03", "a04"]
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr
    assert wait_gone([*agents, *worlds]) == []
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "run"
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 4, {k: s[k] for k in (
        "time_to_converge", "per_agent", "late_controls", "runtime", "agent_deadline_misses")}
    assert s["messages"]["sent"] > 0 and s["messages"]["delivered"] > 0
    assert sorted(s["processes"]["agents"]) == ids
    assert {pid for v in s["processes"]["agents"].values() for pid in v} == set(agents)
    assert (out / "trajectories.png").exists() and (out / "logs" / "a01.log").exists()


def test_lockstep_twice_identical_and_equal_to_sim(small_scenario, tmp_path):
    summaries = []
    for k in range(2):
        out = tmp_path / f"ls{k}"
        r = subprocess.run([ZFLEET, "run", str(small_scenario), "--lockstep", "--no-plots",
                            "--out", str(out)], capture_output=True, text=True, env=ENV,
                           timeout=180)
        assert r.returncode == 0, r.stderr
        summaries.append(json.loads((out / "summary.json").read_text()))
    r = subprocess.run([ZFLEET, "sim", str(small_scenario), "--no-plots", "--out",
                        str(tmp_path / "sim")], capture_output=True, text=True, env=ENV,
                       timeout=180)
    assert r.returncode == 0, r.stderr
    sim = json.loads((tmp_path / "sim" / "summary.json").read_text())
    a, b = summaries
    for key in ("min_distance", "collisions", "violations", "converged", "time_to_converge",
                "per_agent", "messages"):
        assert a[key] == b[key], key
    # Lock-step delivers at exact simulated times with the simulator's channel and
    # decision function: the tolerance we document is 0.05 m on the smallest
    # distance; in practice they agree exactly.
    assert abs(a["min_distance"]["AA"] - sim["min_distance"]["AA"]) <= 0.05
    assert a["per_agent"] == sim["per_agent"]


def test_agents_among_obstacles_over_zenoh_match_the_simulator(tmp_path):
    """Static obstacles for real: each agent process builds the plan (17) for its own
    goal and applies the obstacle cap and slide. Four agents swap places round three
    obstacles (the default 2 cm blend); lock-step gives the simulator's run exactly."""
    from tests.support.scenarios import obstacle_four_way

    scen = tmp_path / "o4.toml"
    scen.write_text(obstacle_four_way("o4", 40.0))
    out = tmp_path / "run"
    r = subprocess.run([ZFLEET, "run", str(scen), "--lockstep", "--no-plots", "--out",
                        str(out)], capture_output=True, text=True, env=ENV, timeout=180)
    assert r.returncode == 0, r.stderr
    run = json.loads((out / "summary.json").read_text())
    r = subprocess.run([ZFLEET, "sim", str(scen), "--no-plots", "--out", str(tmp_path / "sim")],
                       capture_output=True, text=True, env=ENV, timeout=180)
    assert r.returncode == 0, r.stderr
    sim = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert run["collisions"] == 0 and run["violations"] == 0 and run["converged"] == 4
    assert run["min_distance"]["obstacle"] > 0.0
    assert run["per_agent"] == sim["per_agent"]
    assert run["min_distance"] == sim["min_distance"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stopping_the_launcher_stops_every_child(small_scenario, tmp_path, sig):
    p = _start(str(small_scenario), "--set", "sim.duration=300", "--out", str(tmp_path / "o"))
    agents, worlds = _fleet_pids(p, 4)
    time.sleep(1.0)
    p.send_signal(sig)
    _, stderr = p.communicate(timeout=30)
    assert p.returncode == 1, stderr  # interfaces.md: not a completed run
    assert f"stopped by {sig.name}" in stderr
    assert wait_gone([*agents, *worlds]) == []


def test_sigkilled_launcher_takes_its_fleet_with_it(small_scenario, tmp_path):
    p = _start(str(small_scenario), "--set", "sim.duration=300", "--out", str(tmp_path / "o"))
    agents, worlds = _fleet_pids(p, 4)
    p.kill()
    p.communicate(timeout=30)
    assert wait_gone([*agents, *worlds]) == []


def test_agent_without_world_fails_loudly(small_scenario):
    r = subprocess.run([ZFLEET, "agent", str(small_scenario), "--id", "a01", "--connect",
                        "tcp/127.0.0.1:9", "--world-timeout", "1"], capture_output=True,
                       text=True, env=ENV, timeout=60)
    assert r.returncode == 1
    assert "no world process found" in r.stderr


def test_agent_with_unknown_id_is_bad_input(small_scenario):
    r = subprocess.run([ZFLEET, "agent", str(small_scenario), "--id", "zz"],
                       capture_output=True, text=True, env=ENV, timeout=60)
    assert r.returncode == 2 and "zz" in r.stderr and "a01" in r.stderr


def test_alive_helper_sees_zombies_as_gone():
    p = subprocess.Popen(["sleep", "0.1"])
    time.sleep(0.3)
    assert not alive(p.pid)  # exited, not yet reaped: a zombie counts as gone
    p.wait()


def test_parked_agents_step_aside_for_a_jammed_one_over_zenoh(tmp_path):
    # tests/unit/test_yield.py's wall, with real processes: five agents parked 1.7 m
    # apart in a line, one that must cross it. Without stepping aside it never does
    # (the unit test shows that in zfleet sim); here the jam flag has to travel
    # agent -> world -> parked agents over Zenoh for it to get through.
    lines = ['name = "wall"', "[sim]", "duration = 60.0", "control_period = 0.05",
             "dt = 0.01", "seed = 1", "goal_tolerance = 0.1"]
    for k in range(5):
        y = 1.7 * (k - 2)
        lines += ["[[agents]]", f'id = "p{k}"', 'class = "A"',
                  f"start = [0.0, {y + 0.01}, 1.5707963]", f"goal = [0.0, {y}, 1.5707963]"]
    lines += ["[[agents]]", 'id = "a0"', 'class = "A"', "start = [-4.0, 0.4, 0.0]",
              "goal = [4.0, 0.3, 0.0]"]
    scenario = tmp_path / "wall.toml"
    scenario.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    r = subprocess.run([ZFLEET, "run", str(scenario), "--speed", "4", "--no-plots", "--out",
                        str(out)], capture_output=True, text=True, env=ENV, timeout=240)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["per_agent"]["a0"]["final_distance_to_goal"] <= 0.1, s["per_agent"]["a0"]
    assert s["converged"] == 6


def test_a_world_stopped_before_the_end_of_its_run_exits_1(small_scenario, tmp_path):
    # interfaces.md keeps 0 for a completed run: a world stopped by SIGTERM (docker
    # stop, say) still writes what it has, and says it stopped
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = subprocess.Popen([ZFLEET, "world", str(small_scenario), "-l", f"tcp/127.0.0.1:{port}",
                          "--start-timeout", "60", "--no-plots", "--out", str(tmp_path / "w")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    time.sleep(3.0)  # waiting for agents that never come
    p.send_signal(signal.SIGTERM)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 1, stderr
    assert "world: stopped at t = 0.00 s of 45 s" in stderr
    assert (tmp_path / "w" / "summary.json").exists()

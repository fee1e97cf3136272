"""Faults with real signals in zfleet run: kill, pause/resume and restart."""

from __future__ import annotations

import json
import subprocess

import pytest

from tests.e2e.conftest import ENV, ZFLEET, alive
from tests.support.scenarios import chased, dead_in_the_road


def _run(scenario, tmp_path, *sets, speed="4"):
    out = tmp_path / "out"
    args = [ZFLEET, "run", str(scenario), "--speed", speed, "--no-plots", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    r = subprocess.run(args, capture_output=True, text=True, env=ENV, timeout=240)
    assert r.returncode == 0, r.stderr
    return json.loads((out / "summary.json").read_text())


def test_killed_agent_is_avoided_by_the_others(tmp_path):
    # The bundled four-way crossing: w1 dies in the middle of it, w2 follows it
    # in the same lane and the cross traffic passes; a class-B would not avoid
    # the body, so this scenario has none.
    # 100 s: in zfleet sim everyone else arrives by 65 s in 17 of 18 kill times
    # between 13.8 and 14.2 s; a real-time run under the load of the whole suite
    # once had one agent short of its goal at 80 s.
    s = _run("crossing", tmp_path, "sim.duration=100",
             'faults=[{at = 14.0, kind = "kill", targets = ["w1"]}]', speed="5")
    (kill,) = [f for f in s["faults"] if f["kind"] == "kill"]
    assert kill["targets"] == ["w1"] and kill["by"] == "launcher"
    (pid,) = s["processes"]["agents"]["w1"]
    assert not alive(pid)
    assert s["collisions"] == 0 and s["violations"] == 0
    short = {k: v for k, v in s["per_agent"].items()
             if k != "w1" and v["final_distance_to_goal"] > 0.1}
    assert not short, short
    # and the summary names the dead one, which never got home
    (dead,) = s["not_converged"]
    assert dead["id"] == "w1" and dead["first_arrival"] is None and dead["stopped"] == "killed"
    assert dead["final_distance_to_goal"] == s["per_agent"]["w1"]["final_distance_to_goal"]
    # The world saw w1 go: its liveliness token died with the process. (Whether a
    # control period also went unanswered first is a race with that news.)
    (left,) = [e for e in s["presence"] if e["id"] == "w1"]
    assert left["event"] == "left" and 14.0 <= left["t"] <= 16.0, s["presence"]


def test_pause_then_resume_rejoins(small_scenario, tmp_path):
    # 55 s: with the pause the meeting resolves at 28-37 s (5 runs), close to the
    # fixture's 45
    s = _run(small_scenario, tmp_path, "sim.duration=55",
             'faults=[{at = 3.0, kind = "pause", targets = ["a02"], duration = 3.0}]')
    kinds = [f["kind"] for f in s["faults"]]
    assert kinds == ["pause", "resume"]
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 4, s["per_agent"]  # a02 too: it picked up where the world is now
    assert s["runtime"]["deadline_misses"] > 0
    # SIGSTOP for 3 s (60 periods): no class-B in a02's view then, so its control came
    # with no plan; the world held it for 0.2 s and then braked the robot for the rest
    # (its session outlives the pause)
    late = s["late_controls"]
    assert late["held"] >= 4 and late["braked"] >= 40 and late["longest"] >= 50, late
    # and when: braked from the end of the hold until about the resume
    assert any(3.0 < t0 < 3.8 and t1 - t0 > 2.0 for t0, t1 in s["brakes"]["a02"]), s["brakes"]




def test_a_paused_agent_s_robot_plays_its_plan_with_a_class_b_in_view(tmp_path):
    """b01 catches up with a01 from behind; a01 is SIGSTOPped at 3 s, b01 1.2 m behind
    it (in view): the world plays the plan a01's last control carried (1 s, 20
    periods), then brakes the robot (measured: 20 planned; zfleet sim, the same fault:
    0.41 m further than without a plan)."""
    f = tmp_path / "chased.toml"
    f.write_text(chased())
    s = _run(f, tmp_path, 'faults=[{at = 3.0, kind = "pause", targets = ["a01"], '
             'duration = 10.0}]', speed="4")
    late = s["late_controls"]
    assert 18 <= late["planned"] <= 21 and late["braked"] >= 150, late
    assert s["collisions"] == 0 and s["violations"] == 0  # b01 into the paused robot: uncounted


@pytest.mark.slow
def test_restart_with_the_same_id_rejoins(small_scenario, tmp_path):
    # 60 s, not the fixture's 45: with the restart the four-way meeting takes 23-41 s
    # to resolve (12 runs, before and after 2026-12-15's changes), and one make test
    # run ended at 45 s with an agent still on its way.
    s = _run(small_scenario, tmp_path, "sim.duration=60",
             'faults=[{at = 5.0, kind = "restart", targets = ["a03"]}]')
    assert len(s["processes"]["agents"]["a03"]) == 2  # a new process, a new incarnation
    assert [e["event"] for e in s["presence"] if e["id"] == "a03"] == ["left", "joined"]
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 4, s["per_agent"]


def test_a_class_b_into_the_killed_robot_is_reported_apart(tmp_path):
    """zfleet run keeps the killed robot's B–B pair out of the counts as zfleet sim
    does (world.safety): the world knows the launcher's schedule. b01 drives over the
    spot where a01 was killed at 1 s; a02, far off, arrives."""
    f = tmp_path / "road.toml"
    f.write_text(dead_in_the_road(20.0))
    s = _run(f, tmp_path, 'faults=[{at = 1.0, kind = "kill", targets = ["a01"]}]', speed="4")
    (kill,) = [x for x in s["faults"] if x["kind"] == "kill"]
    assert kill["by"] == "launcher"
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["uncounted"]["collision_pairs"] == ["a01-b01"]
    assert s["per_agent"]["a02"]["final_distance_to_goal"] <= 0.1

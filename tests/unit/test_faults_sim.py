"""Faults in zfleet sim (modelled): kill, pause/resume, restart, partition,
degrade; each is applied, listed in summary.json, and the fleet stays safe."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.scenario import load_scenario
from tests.support.scenarios import dead_in_the_road
from world.sim import simulate


def test_killed_agent_mid_crossing_is_avoided_by_the_others():
    s = simulate(load_scenario("crossing", ['faults=[{at = 14.0, kind = "kill", '
                                            'targets = ["w1"]}]'])).summary
    assert [f["kind"] for f in s["faults"]] == ["kill"]
    assert s["collisions"] == 0 and s["violations"] == 0
    others = {k: v for k, v in s["per_agent"].items() if k != "w1"}
    assert all(v["final_distance_to_goal"] <= 0.1 for v in others.values()), others
    assert s["per_agent"]["w1"]["final_distance_to_goal"] > 0.1  # it stayed where it died
    # and the summary says why it is not home, and so does the closing line
    from world.cli import _short_line

    (dead,) = s["not_converged"]
    assert dead["id"] == "w1" and dead["stopped"] == "killed" and dead["first_arrival"] is None
    assert _short_line(dead).startswith("w1 ") and "(killed, never home;" in _short_line(dead)
    # silent but sensed: the others treated it as class-B
    assert s["cases"]["b"] + s["cases"]["d"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("dead", ["a02", "a16", "a17", "a18"])
def test_a_robot_killed_near_anothers_goal_does_not_keep_it_away(dead):
    """paper-20, one agent killed 3 s in, near its start and so near another's goal
    (1.14-1.23 m, farther than d_r = 1 m). A dead robot stands still, and its speed
    bound is its sensed speed, 0 (Robust.silent_margin = 0). With sensed + 0.2 m/s,
    (25) kept that neighbour 0.23-0.27 m off its goal for the rest of the run
    (a02 -> a09, a16 -> a05, a17 -> a05, a18 -> a08; 2026-12-19). A goal within d_r
    of the body stays out of reach: (19) has no goal term there (docs/protocol.md §8)."""
    s = simulate(load_scenario("paper-20", [
        f'faults=[{{at = 3.0, kind = "kill", targets = ["{dead}"]}}]'])).summary
    assert s["collisions"] == 0 and s["violations"] == 0, s["violation_pairs"]
    others = {k: v["final_distance_to_goal"] for k, v in s["per_agent"].items() if k != dead}
    assert all(d <= 0.1 for d in others.values()), others


def test_pause_then_resume_rejoins_and_the_fleet_stays_safe():
    s = simulate(load_scenario("crossing", [
        'faults=[{at = 12.0, kind = "pause", targets = ["e1"], duration = 4.0}]'])).summary
    kinds = [(f["kind"], f["at"]) for f in s["faults"]]
    assert kinds == [("pause", 12.0), ("resume", 16.0)]
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == s["agents"]["A"]


def test_an_agent_still_paused_at_the_end_is_named_so():
    s = simulate(load_scenario("crossing", [
        "sim.duration=30",
        'faults=[{at = 5.0, kind = "pause", targets = ["e1"], duration = 100.0}]'])).summary
    stopped = {r["id"]: r["stopped"] for r in s["not_converged"]}
    assert stopped["e1"] == "paused"  # the others are only not there yet at 30 s
    assert all(v is None for k, v in stopped.items() if k != "e1")


def test_restart_with_the_same_id_rejoins():
    s = simulate(load_scenario("circle", [
        'faults=[{at = 10.0, kind = "restart", targets = ["a03"]}]'])).summary
    assert [f["kind"] for f in s["faults"]] == ["restart"]
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == s["agents"]["A"]


def test_partition_and_degrade_are_applied_and_undone():
    s = simulate(load_scenario("circle", [
        'faults=[{at = 8.0, kind = "partition", targets = ["a01", "a02"], duration = 6.0},'
        ' {at = 5.0, kind = "degrade", targets = ["a05"], duration = 10.0,'
        ' channel = {delay = 0.3, loss = 0.5}}]'])).summary
    kinds = [(f["kind"], f["at"]) for f in s["faults"]]
    assert kinds == [("degrade", 5.0), ("partition", 8.0), ("heal", 14.0), ("restore", 15.0)]
    assert s["messages"]["dropped"] > 0
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == s["agents"]["A"]


@pytest.mark.parametrize("channel", [
    ["channel.delay=0.2", "channel.jitter=0.05", "channel.loss=0.3"],
    ["channel.delay=0.3", "channel.jitter=0.1", "channel.loss=0.5",
     "channel.burst={p_good_bad=0.05,p_bad_good=0.3,loss_bad=0.9}"],
])
@pytest.mark.parametrize("name", ["circle", "crossing", "paper-20"])
def test_stale_information_stays_safe(name, channel):
    s = simulate(load_scenario(name, channel)).summary
    assert s["collisions"] == 0
    if "channel.loss=0.3" in channel:
        assert s["violations"] == 0
    assert s["converged"] >= 0.9 * s["agents"]["A"]
    assert s["messages"]["age_p99"] > 0.2  # the information really was old


def _blocked_goal(fault: str, body: tuple[float, float] = (2.3, 0.3)) -> dict:
    """a00 drives 8 m east to a goal at (2, 0); a01 stands at ``body`` (0.42 m from that
    goal by default) when ``fault`` strikes it, 0.1 s in, before it has moved 5 cm; its
    own goal is 6 m north."""
    from protocol.scenario import parse_scenario

    sc = load_scenario("crossing").to_dict()
    sc["agents"] = [
        {"id": "a00", "class": "A", "start": [-6.0, 0.0, 0.0], "goal": [2.0, 0.0]},
        {"id": "a01", "class": "A", "start": [body[0], body[1], 1.5708],
         "goal": [body[0], body[1] + 6.0]},
    ]
    sc["sim"]["duration"] = 80.0
    sc["faults"] = [dict(at=0.1, targets=["a01"], **({"kind": "kill"} if fault == "kill" else
                                                      {"kind": "pause", "duration": 40.0}))]
    res = simulate(parse_scenario(sc, f"blocked-goal:{fault}"))
    tr = res.world.recorder.finish()
    i = list(tr.ids).index("a00")
    late = tr.t >= 50.0
    xy = tr.poses[late, i, :2]
    res.summary["late_path"] = float(np.hypot(*(xy[1:] - xy[:-1]).T).sum())
    return res.summary


def test_a_goal_a_dead_robot_covers_is_waited_at_and_a_paused_ones_is_reached_after():
    """Killed, the robot covers a00's goal for good: a00 waits beside it (it circled it
    at 0.2-0.25 m/s before, 4-5 m every 20 s: bench.scan four-way-kill 2). Paused, it
    drives off when it resumes, and a00 then arrives."""
    dead = _blocked_goal("kill")
    assert dead["collisions"] == 0 and dead["violations"] == 0
    assert dead["per_agent"]["a00"]["final_distance_to_goal"] > 0.1
    assert dead["late_path"] < 0.01 and dead["rules"]["blocked_goal"] > 0
    paused = _blocked_goal("pause")
    assert paused["collisions"] == 0 and paused["violations"] == 0
    assert paused["converged"] == 2, paused["per_agent"]


@pytest.mark.parametrize(("gap", "angle"), [
    (0.9, 2.4), (0.9, -1.6), (0.95, -2.4), (1.05, -2.8), (0.82, 0.0),
    (0.9, 3.1416), (1.0, 3.1416), (0.95, -2.8), (0.82, 2.8), (0.81, -3.0)])
def test_a_goal_just_past_a_dead_robot_is_reached(gap, angle):
    """The dead robot 0.82-1.05 m from a00's goal (d_m to about d_r): within d_r of it (19)
    has no goal term and homing's 0.3 m was never reached, so a00 circled it 1.1 m off
    for good, 0.3-0.62 m from its goal. Jammed beside a standing silent body, it now
    homes, and does not count that body as occupying the goal (homing's own check asks
    for d_m + 5 cm round the goal: at 0.82 m it would never home) (docs/reliability.md
    §2). Where the body stands in the straight way (the last two), homing pressed a00
    against it: it now goes round along the body's tangent first. A goal on the body's
    d_m ring (the last two): the goal term's curves reach it only through the ring, and
    a00 stood pressed 0.18 m short; it now goes round at the goal's own radius."""
    import math

    s = _blocked_goal("kill", (2.0 + gap * math.cos(angle), gap * math.sin(angle)))
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["per_agent"]["a00"]["final_distance_to_goal"] <= 0.1, s["per_agent"]




@pytest.mark.parametrize("fault", ['{at = 0.1, kind = "kill", targets = ["a01"]}',
                                   '{at = 0.1, kind = "pause", targets = ["a01"], '
                                   'duration = 25.0}'])
def test_a_class_b_driving_into_a_stopped_robot_is_reported_but_not_counted(tmp_path, fault):
    """protocol.md: a crashed class-A is, to everyone else, exactly a class-B; and
    B–B pairs are not counted. b01 drives over the spot where a01 stopped at 0.1 s:
    summary.json lists that pair under "uncounted", not in its collisions. (Without a
    plan: with one, the paused a01's robot plays it for a second and stops off b01's
    road.)"""
    f = tmp_path / "road.toml"
    f.write_text(dead_in_the_road(30.0))
    s = simulate(load_scenario(str(f), [f"faults=[{fault}]",
                                        "robust.plan_horizon=0"])).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["collision_pairs"] == [] and s["min_distance"]["AB"] > 0.8
    un = s["uncounted"]
    assert un["collision_pairs"] == ["a01-b01"] and un["violation_pairs"] == ["a01-b01"]
    # the paused robot first holds its last command for world.core.HOLD (0.2 s)
    assert un["min_distance"] < (0.1 if "kill" in fault else 0.15)


@pytest.mark.parametrize("faults", [
    '{at = 0.1, kind = "partition", targets = ["a01"], duration = 25.0}',
    '{at = 0.1, kind = "pause", targets = ["a01"], duration = 9.9}',
    '{at = 0.1, kind = "kill", targets = ["a01"]}, {at = 10.0, kind = "restart", '
    'targets = ["a01"]}'])
def test_a_robot_that_runs_its_process_avoids_the_class_b_and_is_counted(tmp_path, faults):
    """The same road with a01 parked on it, partitioned (it still senses b01 and avoids
    it), or stopped but running again, resumed or restarted, at 10 s, before b01 comes
    at 16 s: every pair of it is counted, and none is left out."""
    f = tmp_path / "road.toml"
    f.write_text(dead_in_the_road(30.0).replace("goal = [0.0, 8.0]", "goal = [0.0, 0.3]"))
    s = simulate(load_scenario(str(f), [f"faults=[{faults}]"])).summary
    assert s["uncounted"] == {"min_distance": None, "collisions": 0, "violations": 0,
                              "collision_pairs": [], "violation_pairs": []}
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["min_distance"]["AB"] is not None and s["min_distance"]["AB"] < 2.0


def test_a_goal_on_a_dead_robots_ring_is_reached_from_beyond_it():
    """The fault sweep's random-12A4B crowd 8, a06 killed at 2.15 s (ideal channel): a04's
    goal is 0.797 m east of the body and a04 came back to it from further east, lined up
    with it. Going round the ring at a full tangent, it chose its side by a hair and
    flipped for 110 s, 0.2 m short; with the tangent scaled down near the goal's
    bearing it goes straight in."""
    from bench.faults import build_scenario, fault_override

    sc = build_scenario("random-12A4B", 8, ["sim.seed=8", fault_override("kill", "a06", 2.15,
                                                                         None)])
    s = simulate(sc).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    short = {k: v["final_distance_to_goal"] for k, v in s["per_agent"].items()
             if k != "a06" and v["final_distance_to_goal"] > sc.sim.goal_tolerance}
    assert not short, short

"""bench.scan's drawn families: each is a scenario the validator accepts, written as
the TOML text ``zfleet sim FILE`` would read (the scan's figures are in
docs/reliability.md §4.5)."""

from __future__ import annotations

import tomllib

import pytest

from bench import scan
from protocol.scenario import ScenarioError, parse_scenario


@pytest.mark.parametrize("family", ["field", "field-fig5", "field-crowd"])
def test_obstacle_fields_are_feasible_and_keep_their_obstacles_and_scale(family):
    for seed in range(3):
        drawn = scan.FAMILIES[family](seed)
        sc = parse_scenario(tomllib.loads(scan.to_toml(f"{family}-{seed}", seed, drawn,
                                                       scan.CHANNELS["bad"])), family)
        assert len(sc.obstacles) == len(drawn[3]) >= 3
        assert [o.center for o in sc.obstacles] == [tuple(o["center"]) for o in drawn[3]]
        assert sc.channel.loss == 0.5 and sc.sim.seed == seed
        if family != "field-crowd":  # one robot, to a goal pose of any heading
            assert len(sc.class_a) == 1 and sc.class_a[0].goal[2] == drawn[0][0]["goal"][2]
        if family == "field-fig5":  # the figure's scale, not the default robot's
            assert sc.params.rho == 0.02 and sc.params.k_u == 0.075
            assert sc.sim.control_period == 0.01 and sc.sim.goal_tolerance == 0.01
        else:
            assert sc.params.rho == 0.4 and sc.sim.control_period == 0.05


def test_a_field_run_reaches_every_goal_without_touching_an_obstacle():
    res = scan.run_one(("field", 1, "mid"))
    assert res["collisions"] == 0 and res["violations"] == 0
    assert res["converged"] == res["A"] == 1 and res["min_distance"]["obstacle"] > 0.0
    assert res["short"] == [] and res["pushed"] == [] and res["taken"] == []


def test_a_circle_swap_with_class_b_leaving_at_the_end_names_who_was_pushed_off():
    # circle-b 9427: a00 and a11 home by 54 s, pushed off their goals by a class-B
    # leaving through the far side of the circle as the run ends (docs/protocol.md §16)
    res = scan.run_one(("circle-b", 9427, "ideal"))
    assert res["violations"] == 0 and res["short"] == ["a00", "a11"]
    assert [(i, b) for i, b, _d in res["pushed"]] == [("a00", "b00"), ("a11", "b02")]
    assert all(0.8 < d < 1.25 for _i, _b, d in res["pushed"])
    # b02 stands 0.65 m from a11's goal (nobody could stand on it now); a00's is free
    assert [(i, b) for i, b, _d in res["taken"]] == [("a11", "b02")]
    assert 0.0 < res["taken"][0][2] < 0.8


def test_ring_draws_class_a_circle_swaps_from_sparse_to_tight():
    import math

    sizes = set()
    for seed in range(12):
        agents, duration, faults = scan.FAMILIES["ring"](seed)[:3]
        assert faults == [] and all(a["class"] == "A" for a in agents)
        assert 8 <= len(agents) <= 30
        radius = [math.hypot(*a["start"][:2]) for a in agents]
        assert min(radius) > 2.8  # at least 3 m, less the 4 cm jitter
        for a in agents:  # each goal opposite its start, 4 cm and 0.02 rad or so off
            assert math.hypot(a["start"][0] + a["goal"][0], a["start"][1] + a["goal"][1]) < 1.0
        assert duration >= 150.0
        sizes.add(len(agents))
        text = scan.to_toml(f"ring-{seed}", seed, (agents, duration, faults),
                            scan.CHANNELS["ideal"])
        try:
            sc = parse_scenario(tomllib.loads(text), "ring")
        except ScenarioError:  # two starts nearer than d_m: the scan does not run it
            continue
        assert len(sc.class_a) == len(agents)
    assert len(sizes) >= 6  # the fleet size varies


def test_tight_draws_goals_just_beyond_d_m_apart_that_the_validator_accepts():
    import math

    nearest = []
    for seed in range(6):
        drawn = scan.FAMILIES["tight"](seed)
        agents = drawn[0]
        assert 12 <= len(agents) <= 24 and all(a["class"] == "A" for a in agents)
        goals = [a["goal"] for a in agents]
        gaps = [math.dist(p, q) for i, p in enumerate(goals) for q in goals[i + 1:]]
        assert min(gaps) >= 0.81
        nearest.append(min(gaps))
        sc = parse_scenario(tomllib.loads(scan.to_toml(f"tight-{seed}", seed, drawn,
                                                       scan.CHANNELS["mid"])), "tight")
        assert len(sc.class_a) == len(agents) and sc.sim.duration == 250.0
    assert min(nearest) < 0.85  # some goals really are that near each other

"""zfleet sim in process: the paper's experiments reproduced, determinism,
the summary's contract, and a seeded property test over random scenarios."""

from __future__ import annotations

import math

import pytest

from protocol.scenario import load_scenario, parse_scenario
from tests.support.gen import (
    circling_class_b,
    dense_crossing,
    perturbed_circle,
    perturbed_starts,
    random_crossing,
)
from world.sim import simulate

REQUIRED = {"scenario", "mode", "duration", "agents", "min_distance", "collisions", "violations",
            "converged", "time_to_converge", "per_agent", "messages", "runtime"}


def _safe_and_arrived(s: dict) -> None:
    assert s["collisions"] == 0, s["violation_pairs"]
    assert s["violations"] == 0, s["violation_pairs"]
    assert s["converged"] == s["agents"]["A"], s["per_agent"]


def test_paper_static_reaches_goal_without_touching_an_obstacle():
    s = simulate(load_scenario("paper-static")).summary
    assert s["converged"] == 1
    assert s["min_distance"]["obstacle"] > 0.0
    assert s["collisions"] == 0
    assert s["per_agent"]["a01"]["final_distance_to_goal"] < 0.01


@pytest.mark.parametrize("name", ["paper-20", "paper-20-classB", "circle", "crossing"])
def test_bundled_scenarios_are_safe_and_converge(name):
    s = simulate(load_scenario(name)).summary
    _safe_and_arrived(s)
    assert s["min_distance"]["AA"] >= 0.8
    if s["agents"]["B"]:
        assert s["min_distance"]["AB"] >= 0.8
        assert s["cases"]["b"] + s["cases"]["d"] > 0  # class-B encounters really happened
    assert s["time_to_converge"] is not None and s["time_to_converge"] < s["duration"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_paper_20_survives_start_perturbations(seed):
    """The class-A crowd's outcome does not hang on its exact starts: moved by up to
    2 cm and 0.02 rad, paper-20 stays clean (8 of 8 seeds measured)."""
    _safe_and_arrived(simulate(perturbed_starts(load_scenario("paper-20"), seed)).summary)


@pytest.mark.slow
def test_paper_20_classB_survives_start_perturbations():
    """paper-20-classB under 2 cm changes of its starts: 4 class-B driving through the
    point where 16 class-A agents converge, sensed only 1.25 m away. This pinned agents
    in 11 of 24 variants before busy neighbours weighed k_b (docs/reliability.md §4.2);
    of these 8, variant 0 violated d_m until the plane choice became the default (a
    neighbour just come into view, not yet heard, starts it in that encounter:
    Robust.plane_age). All 8 are clean since, and so are all 1440 variants measured on
    three channels on 2026-12-19 (§2)."""
    runs = [simulate(perturbed_starts(load_scenario("paper-20-classB"), seed)).summary
            for seed in range(8)]
    for seed, s in enumerate(runs):
        assert (seed, s["violations"], s["collisions"]) == (seed, 0, 0), s["min_distance"]
        assert s["converged"] == s["agents"]["A"], (seed, s["per_agent"])
    assert runs[0]["rules"]["plane"] > 0


def test_summary_contract_and_determinism():
    sc = load_scenario("circle", ["sim.duration=30", "channel.loss=0.2", "channel.jitter=0.05"])
    a = simulate(sc).summary
    b = simulate(sc).summary
    assert REQUIRED <= set(a)
    assert a["mode"] == "sim" and a["duration"] == pytest.approx(30.0)
    assert set(a["messages"]) >= {"sent", "delivered", "dropped", "rejected", "age_p50", "age_p99"}
    assert set(a["runtime"]) >= {"wall_time", "control_steps", "deadline_misses"}
    assert a["messages"]["dropped"] > 0 and a["messages"]["delivered"] > 0
    for k in ("min_distance", "collisions", "violations", "per_agent", "messages"):
        assert a[k] == b[k]
    assert a["runtime"]["control_steps"] == 8 * round(30 / 0.05)


_PUSHED = """
name = "pushed"
[sim]
duration = 38.0
[[agents]]
id = "a01"
class = "A"
start = [0.0, 0.0, 0.0]
goal = [3.0, 0.0]
[[agents]]
id = "a02"
class = "A"
start = [0.0, 6.0, 0.0]
goal = [30.0, 6.0]
[[agents]]
id = "b01"
class = "B"
start = [-9.0, 0.05, 0.0]
speed = 0.3
"""


def test_agents_not_home_say_how_far_since_when_and_what_is_near():
    """a01 gets home at about 9 s and a class-B driving over its goal is pushing it off
    when the run ends; a02 has 30 m to go in 38 s, with nothing near."""
    import tomllib

    s = simulate(parse_scenario(tomllib.loads(_PUSHED), "pushed")).summary
    assert s["converged"] == 0 and s["violations"] == 0
    short = {r["id"]: r for r in s["not_converged"]}
    assert set(short) == {"a01", "a02"}
    a01, a02 = short["a01"], short["a02"]
    assert 5.0 < a01["first_arrival"] < 15.0 and a01["final_distance_to_goal"] > 0.1
    assert a01["nearest"] == "b01" and 0.8 < a01["nearest_distance"] < 1.25
    assert a02["first_arrival"] is None and a02["nearest"] is None
    assert a02["nearest_distance"] is None and a02["final_distance_to_goal"] > 5.0
    # b01 stands nearer than d_m to a01's goal (it passes 5 cm from it): nobody could be
    # home there now; a02's goal is free
    assert a01["goal_taken_by"] == "b01" and 0.0 < a01["goal_taken_distance"] < 0.8
    assert a02["goal_taken_by"] is None and a02["goal_taken_distance"] is None
    assert a01["stopped"] is None and a02["stopped"] is None  # no fault stopped either
    from world.cli import _short_line

    line = _short_line(a01)
    assert line.startswith("a01 ") and "then off; b01 " in line
    assert f"b01 stands {a01['goal_taken_distance']:.2f} m from its goal" in line
    assert "stands" not in _short_line(a02) and "nothing near" in _short_line(a02)
    # the same figures per agent, and first_arrival for every agent of a run
    assert s["per_agent"]["a01"]["first_arrival"] == a01["first_arrival"]
    assert s["per_agent"]["a01"]["final_distance_to_goal"] == a01["final_distance_to_goal"]
    assert s["per_agent"]["a02"]["first_arrival"] is None
    done = simulate(load_scenario("crossing")).summary
    assert done["not_converged"] == []
    assert all(0.0 < v["first_arrival"] <= done["time_to_converge"]
               for v in done["per_agent"].values())


def test_first_arrival_is_kept_when_an_agent_leaves_its_goal():
    import numpy as np

    from world.summary import Arrivals

    arr = Arrivals(np.array([[0.0, 0.0], [5.0, 0.0]]), 0.1)
    arr.update(1.0, np.array([[0.05, 0.0], [3.0, 0.0]]))
    arr.update(2.0, np.array([[0.5, 0.0], [3.0, 0.0]]))  # pushed off
    arr.update(3.0, np.array([[0.0, 0.0], [5.0, 0.0]]))  # both home
    assert arr.first.tolist() == [1.0, 3.0] and arr.since.tolist() == [3.0, 3.0]
    assert arr.time_to_converge() == 3.0


def test_channel_delay_shows_in_age_of_information():
    s = simulate(load_scenario("circle", ["sim.duration=40", "channel.delay=0.2"])).summary
    assert s["messages"]["age_p50"] >= 0.2


def test_no_neighbours_means_no_conflict_cases():
    s = simulate(load_scenario("paper-static")).summary
    assert s["cases"]["free"] == s["runtime"]["control_steps"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(12))
def test_random_crossings_ideal_channel_are_collision_free(seed):
    """Property: feasible random crossings (8–24 class-A agents), ideal channel."""
    n = 8 + (seed * 5) % 17
    sc = random_crossing(seed, n=n, duration=150.0)
    s = simulate(sc).summary
    _safe_and_arrived(s)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_class_b_traffic_through_random_crowds_is_collision_free_and_all_return(seed):
    """Property: 24 class-A agents crossing while 6 class-B drive through the crowd at
    0.1-0.3 m/s (ideal channel). 250 s, not the generator's 120 s: the class-B are
    still inside at 120 s and push parked agents off their goals (measured, seeds
    0-39: 23.0 of 24 within tolerance at 120 s, each missing one had arrived and was
    yielding to a class-B on its goal; 24 of 24 in all 37 feasible crowds at 250 s).
    Seeds 0-3 as they come; 3 of 218 feasible crowds collide (docs/reliability.md)."""
    sc = random_crossing(seed, n=24, n_b=6, duration=250.0)
    s = simulate(sc).summary
    _safe_and_arrived(s)



@pytest.mark.slow
@pytest.mark.parametrize(("seed", "channel"), [(0, None), (1, None),
                                               (2, {"delay": 0.2, "jitter": 0.05, "loss": 0.3})],
                         ids=["0-ideal", "1-ideal", "2-0.2s-30%"])
def test_class_b_that_circle_through_a_circle_swap_are_avoided(seed, channel):
    """Class-B that turn (turn_rate != 0) and never leave: moving obstacles circling
    where a circle swap crosses. Every class-A predicts a class-B along a straight
    line; these curve. Seeds as they come (2026-12-23, this generator's seeds 0-15:
    no collision or violation and every agent arrived, ideal and 0.2 s / 30 %)."""
    sc = circling_class_b(seed, n=10 + 2 * (seed % 4), n_b=1 + seed % 3, channel=channel)
    assert all(b.turn_rate != 0.0 for b in sc.class_b)
    s = simulate(sc).summary
    _safe_and_arrived(s)

@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_perturbed_circle_swaps_are_collision_free(seed):
    s = simulate(perturbed_circle(seed, n=6 + seed, radius=5.0 + seed * 0.5)).summary
    _safe_and_arrived(s)


@pytest.mark.slow
def test_a_jammed_circle_swap_flows_round_under_delay_and_loss():
    """24 agents swapping across a circle of radius 8 m over a 0.2 s / 30 % channel:
    with radial nodes (swirl 0, the paper) the whole crowd jams in the centre and
    nobody arrives in 200 s (measured: 0 of 24); once jammed agents swirl, every one
    arrives (docs/protocol.md §8)."""
    ch = {"delay": 0.2, "jitter": 0.05, "loss": 0.3}
    s = simulate(perturbed_circle(2, n=24, radius=8.0, duration=200.0, channel=ch)).summary
    _safe_and_arrived(s)


@pytest.mark.slow
@pytest.mark.parametrize("make", [lambda: dense_crossing(2), lambda: dense_crossing(7),
                                  lambda: perturbed_circle(1, n=24)],
                         ids=["dense-2", "dense-7", "circle24-1"])
def test_agents_that_turn_at_most_2_rad_s_arrive(make):
    """ω_max = 2 rad/s (a real robot's, against the default 10): without slowing while
    (26) saturates, one or two agents in each of these circled near parked ones for
    good (0.24 m loops at 0.49 m/s, its heading 1-2.5 rad off the field)."""
    sc = make()
    data = sc.to_dict()
    data["params"]["omega_max"] = 2.0
    s = simulate(parse_scenario(data, sc.source)).summary
    _safe_and_arrived(s)


def test_random_generator_is_feasible_and_seeded():
    a = random_crossing(3, n=10)
    b = random_crossing(3, n=10)
    assert a == b
    starts = [s.start for s in a.agents]
    assert min(math.dist(p[:2], q[:2]) for i, p in enumerate(starts) for q in starts[i + 1:]) >= 0.8


@pytest.mark.slow
def test_random_obstacle_fields_are_never_touched():
    """Seeded random obstacle fields (random goal headings, some pointing back at
    the start): no obstacle is ever touched, every agent converges, and each keeps
    off the touch circle by the speed cap's margin. Seeds 50, 64 and 111 are the
    fields among 0-129 where the agent touched an obstacle before the obstacle speed
    cap; in 50 and 111 it then stopped for good on an obstacle's rear axis, where the
    plan (17) points into it, and in a 4 cm gap between two obstacles, until the
    field slid along both, the nearest last (docs/protocol.md §16). Eight more fields
    (0-7) as a sample: 16 made this one test 36 s of CPU on a slow machine, and
    `make test` has to stay under 10 minutes (130 of 130 fields measured clean,
    README)."""
    from protocol.decision import _CAP_MARGIN
    from tests.support.gen import random_obstacle_field

    for seed in [*range(8), 50, 64, 111]:
        sc = random_obstacle_field(seed)
        s = simulate(sc).summary
        assert s["collisions"] == 0 and s["violations"] == 0, (seed, s["min_distance"])
        margin = _CAP_MARGIN * min(o.blend for o in sc.obstacles)
        assert s["min_distance"]["obstacle"] >= margin * 0.99, (seed, s["min_distance"])
        assert s["converged"] == 1, seed


@pytest.mark.slow
@pytest.mark.parametrize("seed", [6, 8])
def test_agents_pushed_along_obstacles_by_a_crowd_do_not_touch_them(seed):
    """Eight agents crossing through four large obstacles where they all meet: their
    neighbours push them along the obstacles while the heading turns. With the
    obstacle speed cap applied to the start heading of a control period only, these
    fields had 5 and 2 touches (up to 9.5 mm) and 3 of 8 arrived in each; the cap now
    holds for the heading at the period's end too (docs/protocol.md §16)."""
    from tests.support.gen import obstacle_crossing

    s = simulate(obstacle_crossing(seed)).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["min_distance"]["obstacle"] >= 0.0
    assert s["converged"] == 8


def test_an_agent_on_an_obstacles_touch_circle_slides_on():
    """A state measured in an 8-agent obstacle crossing (seed 9, a03, alone): on ϱ_Z
    with the heading a hair inside the tangent. The unslid field's φ̇ cancelled the
    heading's correction and the two speed caps (start and end heading) compounded,
    so it crept at 2e-5 m/s for the rest of the run. It now drives on at once,
    without touching."""
    from protocol.decision import Goal, Memory, decide
    from protocol.fields import AgentBump
    from protocol.params import Robust
    from tests.support.gen import obstacle_crossing
    from world.sim import _goal_obstacles

    sc = obstacle_crossing(9)
    p = sc.params
    (a,) = [a for a in sc.agents if a.id == "a03"]
    goal = Goal.make(*a.goal)
    obs = _goal_obstacles(sc, goal)
    ox, oy = sc.obstacles[0].center
    touch = sc.obstacles[0].radius + p.rho
    x, y, th = -0.01516005, 0.62806007, -0.27858368
    assert abs(math.hypot(x - ox, y - oy) - touch) < 1e-5  # on the touch circle
    mem, bump, rb = Memory(0.05, "a03"), AgentBump(p.d_r, p.d_c), Robust()
    moved = 0.0
    for _ in range(40):  # 2 s
        d = decide(x, y, th, goal, [], p, rb, mem, obs, bump)
        for _ in range(5):
            th += d.omega * 0.01
            x += d.u * math.cos(th) * 0.01
            y += d.u * math.sin(th) * 0.01
            moved += abs(d.u) * 0.01
            assert math.hypot(x - ox, y - oy) - touch >= 0.0
    assert moved > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("seed", [4, 9])
def test_agents_left_alone_on_an_obstacle_all_arrive_and_keep_clear(seed):
    """Of these 8-agent obstacle crossings, 7 and 5 of 8 arrived: the others each
    stalled alone on an obstacle's touch circle. All arrive now, and the cap's margin
    keeps every agent off the touch circle (pressed against it by neighbours for
    long, the clearance had decayed to exactly 0.0)."""
    from tests.support.gen import obstacle_crossing

    s = simulate(obstacle_crossing(seed)).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 8
    assert s["min_distance"]["obstacle"] >= 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("seed", [23, 55])
def test_a_knot_of_agents_between_obstacles_unties_by_detours(seed):
    """In these 8-agent obstacle crossings three agents each were stuck for the last
    150 s: in a pocket between obstacles, pressed against them, jammed ones waiting for
    ones that step aside. Stalled 40 s, an agent now detours to a waypoint off its
    goal's bearing (decide), and everyone arrives, without touching."""
    from tests.support.gen import obstacle_crossing

    s = simulate(obstacle_crossing(seed)).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["min_distance"]["obstacle"] >= 0.0
    assert s["converged"] == 8
    assert s["rules"]["detour"] > 0


_MID = ["channel.delay=0.2", "channel.jitter=0.05", "channel.loss=0.3"]


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "channel"), [(7, []), (20, []), (27, []), (20, _MID)],
                         ids=["7", "20", "27", "20-mid"])
def test_a_goal_in_an_obstacles_blending_zone_is_reached(seed, channel):
    """6 agents crossing 6 scattered obstacles; in these fields a goal lies inside an
    obstacle's blending zone, where the plan (17) swung round it and its agent
    orbited the goal 0.2-0.45 m off for good. Near the goal the agent now steers by
    its goal term alone (homing), still under the obstacle cap and slide. In 27 (and
    20 at 0.2 s / 30 %) the lone agent orbited 0.3-0.5 m off, beyond homing's 0.3 m,
    until an orbit that lasts jam_time without coming nearer homes too."""
    from protocol.scenario import apply_overrides, parse_scenario
    from tests.support.gen import obstacle_field

    sc = obstacle_field(seed)
    if channel:
        sc = parse_scenario(apply_overrides(sc.to_dict(), channel), sc.source)
    s = simulate(sc).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 6, s["per_agent"]
    assert s["min_distance"]["obstacle"] >= 1e-4


def test_a_thin_blending_zone_is_not_crossed_in_one_control_period():
    """The obstacle cap acted inside the blending zone only. With the default 2 cm
    blend under 0.4 m agents at 0.5 m/s (2.5 cm per 50 ms period) an agent could
    start a period outside the zone and end it inside the obstacle: four agents
    swapping places round three obstacles all touched the middle one, by up to 0.6 mm.
    Within a period it now closes at most half the clearance left."""
    import tomllib

    from protocol.decision import _CAP_PERIOD, _obstacle_cap
    from protocol.fields import ObstacleGeom
    from protocol.scenario import parse_scenario
    from tests.support.scenarios import obstacle_four_way

    ob = ObstacleGeom.make(0.0, 0.0, 0.5, 0.02, 0.4, 0.0, 5.0, 0.0)
    for gap in (0.1, 0.03, 0.025, 0.01, 0.001):  # clearance to ϱ_Z, head-on
        x = -(ob.rho_z + gap)
        u = _obstacle_cap(x, 0.0, 1.0, 0.0, 0.5, [ob], 0.05)
        assert 0.0 <= u * 0.05 <= _CAP_PERIOD * gap + 1e-12, (gap, u)
    # far off, or heading away, nothing changes
    assert _obstacle_cap(-2.0, 0.0, 1.0, 0.0, 0.5, [ob], 0.05) == 0.5
    assert _obstacle_cap(-(ob.rho_z + 0.01), 0.0, -1.0, 0.0, 0.5, [ob], 0.05) == 0.5

    sc = parse_scenario(tomllib.loads(obstacle_four_way("o4", 60.0)), "o4")
    assert all(o.blend == 0.02 for o in sc.obstacles)  # the default
    s = simulate(sc).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 4 and s["min_distance"]["obstacle"] > 0.0


@pytest.mark.slow
def test_a_ring_of_agents_pressed_against_obstacles_slides_free():
    """With delay and loss, five of eight agents each ended pressed against an obstacle
    by the next one's repelling node, stalled for good (2 of 8 arrived). Inside an
    obstacle's blending zone the field's inward component is now taken away."""
    from tests.support.gen import obstacle_crossing

    mid = {"delay": 0.2, "jitter": 0.05, "loss": 0.3}
    s = simulate(obstacle_crossing(1, channel=mid)).summary
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["converged"] == 8

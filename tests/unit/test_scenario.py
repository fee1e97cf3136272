"""Scenario files: loading, validation (one case per rule), --set overrides, round trip."""

from __future__ import annotations

import copy
import itertools
import math
from pathlib import Path

import pytest

from protocol.params import Params, Robust
from protocol.scenario import (
    DEFAULT_SCENARIO,
    AgentSpec,
    BurstConfig,
    ChannelConfig,
    Fault,
    NetConfig,
    Obstacle,
    Scenario,
    ScenarioError,
    SimConfig,
    apply_overrides,
    bundled_scenarios,
    check_scenario,
    load_scenario,
    parse_scenario,
)

NAN, INF = float("nan"), float("inf")
DELETE = object()

BASE = {
    "name": "unit",
    "agents": [
        {"id": "a01", "class": "A", "start": [0, 0, 0], "goal": [5, 0.5]},
        {"id": "a02", "class": "A", "start": [0, 3, 0], "goal": [5, 3.5, 0.1]},
        {"id": "b01", "class": "B", "start": [10, 10, 3.1], "speed": 0.3},
    ],
    "obstacles": [{"center": [2.5, -3], "radius": 0.5}, {"center": [2.5, 6], "radius": 0.5}],
    "faults": [{"at": 1.0, "kind": "pause", "targets": ["a01"], "duration": 2.0}],
}


def base() -> dict:
    return copy.deepcopy(BASE)


def put(data: dict, path: str, value: object) -> None:
    """data[path] = value for a dotted path whose all-digit segments index arrays."""
    *parents, last = [int(s) if s.isdigit() else s for s in path.split(".")]
    node = data
    for seg in parents:
        node = node[seg] if isinstance(seg, int) else node.setdefault(seg, {})
    if value is DELETE:
        del node[last]
    else:
        node[last] = value


def problems(changes: dict[str, object]) -> list[tuple[str, str]]:
    data = base()
    for path, value in changes.items():
        put(data, path, value)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    return info.value.problems


# ----------------------------------------------------------------------------
# Bundled scenarios
# ----------------------------------------------------------------------------

BUNDLED = ["circle", "crossing", "paper-20", "paper-20-classB", "paper-static"]


def test_bundled_names():
    assert bundled_scenarios() == BUNDLED
    assert DEFAULT_SCENARIO in BUNDLED


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_loads(name):
    s = load_scenario(name)
    assert isinstance(s, Scenario)
    assert s.name == name
    assert s.source == f"bundled:{name}"
    assert s.class_a
    assert check_scenario(name) == []


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_has_header_comment(name):
    text = (Path(__file__).parents[2] / "protocol" / "scenarios" / f"{name}.toml").read_text()
    assert text.startswith("# ")


def test_default_is_paper_20_with_four_class_b():
    s = load_scenario()
    assert s.name == "paper-20-classB"
    assert (len(s.class_a), len(s.class_b)) == (16, 4)
    assert all(b.speed == 0.3 and b.turn_rate == 0.0 for b in s.class_b)


def test_paper_20_layout():
    s = load_scenario("paper-20")
    assert len(s.class_a) == 20 and not s.class_b
    goals = [a.goal[:2] for a in s.agents]
    starts = [a.start[:2] for a in s.agents]
    assert min(math.dist(p, q) for p, q in itertools.combinations(goals, 2)) >= 2.6
    assert min(math.dist(p, q) for p, q in itertools.combinations(starts, 2)) >= 1.3
    # Not an antipodal swap: no goal is the mirror image of its start.
    assert min(math.dist(a.goal[:2], (-a.start[0], -a.start[1])) for a in s.agents) > 0.5


def test_paper_20_class_b_keeps_the_same_starts_and_goals():
    full = load_scenario("paper-20")
    mixed = load_scenario("paper-20-classB")
    assert [a.start for a in full.agents] == [a.start for a in mixed.agents]
    by_id = {a.id: a for a in full.agents}
    assert all(by_id[a.id].goal == a.goal for a in mixed.class_a)
    for b in mixed.class_b:
        # Each class-B heading points across the middle of the area.
        x, y, th = b.start
        assert abs(x * math.sin(th) - y * math.cos(th)) < 4.0
        assert x * math.cos(th) + y * math.sin(th) < 0


def test_paper_static_layout():
    s = load_scenario("paper-static")
    (agent,) = s.agents
    assert agent.goal[:2] == (-0.1, 0.08)
    assert len(s.obstacles) == 10
    assert all(o.radius == 0.03 and o.blend == 0.02 for o in s.obstacles)
    assert all(-0.6 <= o.center[0] <= 0 and -0.4 <= o.center[1] <= 0.2 for o in s.obstacles)
    assert (s.params.k_u, s.params.k_omega, s.sim.control_period) == (0.075, 2.5, 0.01)


# ----------------------------------------------------------------------------
# Defaults
# ----------------------------------------------------------------------------


def test_defaults_applied():
    s = parse_scenario({"agents": [{"id": "a", "class": "A", "start": [0, 0, 0],
                                    "goal": [1, 1]},
                                   {"id": "b", "class": "B", "start": [3, 3, 1]}]})
    assert s.params == Params()
    assert s.robust == Robust()
    assert s.sim == SimConfig()
    assert s.channel == ChannelConfig()
    assert s.net == NetConfig()
    assert s.name == "unnamed"
    assert s.obstacles == () and s.faults == ()
    assert s.class_b == (AgentSpec("b", "B", (3.0, 3.0, 1.0), None, 0.3, 0.0),)
    assert SimConfig() == SimConfig(0.01, 0.05, 150.0, 1, 0.1, 0.05)
    assert ChannelConfig().range is None


def test_defaults_above_a_lower_u_max_follow_it():
    # k_u and yield_speed default to 0.5 m/s: a file that only slows the robots down
    # gets them at u_max, not an error about fields it never wrote
    s = parse_scenario({**base(), "params": {"u_max": 0.3}})
    assert (s.params.u_max, s.params.k_u, s.params.yield_speed) == (0.3, 0.3, 0.3)
    s = parse_scenario({**base(), "params": {"u_max": 0.4, "k_u": 0.2}})
    assert (s.params.k_u, s.params.yield_speed) == (0.2, 0.4)
    s = parse_scenario({**base(), "params": {"u_max": 2}})  # defaults below it stay
    assert (s.params.k_u, s.params.yield_speed) == (0.5, 0.5)
    # written out, they are checked as written
    for name in ("k_u", "yield_speed"):
        found = problems({"params.u_max": 0.3, f"params.{name}": 0.5})
        assert [p for p, _ in found] == [f"params.{name}"] and "u_max = 0.3" in found[0][1]
    # a bundled file writes k_u out: lowering u_max alone says what to lower with it
    found = problems({"params.u_max": 0.3, "params.k_u": 0.5})
    assert "lower it with u_max" in found[0][1]
    # a coarse dt: the default trajectory sampling (0.05 s) becomes dt
    s = parse_scenario({**base(), "sim": {"dt": 0.1, "control_period": 0.2}})
    assert (s.sim.dt, s.sim.record_every) == (0.1, 0.1)
    found = problems({"sim.dt": 0.1, "sim.control_period": 0.2, "sim.record_every": 0.05})
    assert [p for p, _ in found] == ["sim.record_every"]


def test_ints_become_floats():
    s = parse_scenario(base())
    assert s.agents[0].start == (0.0, 0.0, 0.0)
    assert all(type(x) is float for x in s.agents[0].start)
    s = parse_scenario({**base(), "params": {"u_max": 1}, "sim": {"duration": 60}})
    assert type(s.params.u_max) is float and type(s.sim.duration) is float


def test_goal_theta_defaults_to_bearing_from_start():
    s = parse_scenario(base())
    assert s.agents[0].goal == (5.0, 0.5, math.atan2(0.5, 5.0))
    assert s.agents[1].goal == (5.0, 3.5, 0.1)  # explicit theta kept
    assert s.agents[2].goal is None  # class-B: optional


def test_parsed_model():
    s = parse_scenario(base())
    assert s.obstacles[0] == Obstacle((2.5, -3.0), 0.5, 0.02)
    assert s.faults == (Fault(1.0, "pause", ("a01",), 2.0, None),)
    assert [a.id for a in s.class_a] == ["a01", "a02"]
    assert [a.id for a in s.class_b] == ["b01"]


# ----------------------------------------------------------------------------
# Validation: one case per rule, exact paths
# ----------------------------------------------------------------------------

RULES = [
    # id, changes, expected problem paths, a word of the message
    ("name-type", {"name": 3}, ["name"], "string"),
    ("name-empty", {"name": " "}, ["name"], "empty"),
    ("table-type", {"params": 3}, ["params"], "table"),
    ("sim-table-type", {"sim": [1]}, ["sim"], "table"),
    ("params-nan", {"params.rho": NAN}, ["params.rho"], "finite"),
    ("params-bool", {"params.rho": True}, ["params.rho"], "finite number"),
    ("params-huge-int", {"params.rho": 10**400}, ["params.rho"], "finite"),
    ("params-positive", {"params.k_u": -0.1}, ["params.k_u"], "> 0"),
    ("params-order", {"params.d_c": 2.0}, ["params.d_m"], "d_c <= R_c"),
    ("params-k_u", {"params.k_u": 1.5}, ["params.k_u"], "u_max"),
    ("params-k_omega_b", {"params.k_omega_b": -1.0}, ["params.k_omega_b"], ">= 0"),
    ("params-swirl", {"params.swirl": 2.0}, ["params.swirl"], "(-pi/2, pi/2)"),
    ("params-jam_time", {"params.jam_time": -1.0}, ["params.jam_time"], ">= 0"),
    ("params-yield_speed", {"params.yield_speed": -0.1}, ["params.yield_speed"], "[0, u_max"),
    ("params-yield_speed-fast", {"params.yield_speed": 1.5}, ["params.yield_speed"], "m/s"),
    ("params-rho_eps", {"params.rho_eps": -0.1}, ["params.rho_eps"], ">= 0"),
    ("params-phi_dot_fade", {"params.phi_dot_fade": -0.5}, ["params.phi_dot_fade"], ">= 0"),
    ("params-goal_radius", {"params.goal_radius": -0.01}, ["params.goal_radius"], ">= 0"),
    ("params-hysteresis", {"params.hysteresis": -0.05}, ["params.hysteresis"], ">= 0"),
    ("params-epsilon_i", {"params.epsilon_i": 1.0}, ["params.epsilon_i"], "(0, 1)"),
    # d_r - epsilon is 0.7899999999999999 in floats: the message says 0.79
    ("params-epsilon", {"params.d_r": 0.84, "params.epsilon": 0.05}, ["params.epsilon"],
     "d_r - epsilon = 0.79"),
    ("params-d_m-touch", {"params.d_m": 0.7}, ["params.d_m"], "2*rho"),
    ("robust-negative", {"robust.stale_timeout": -1}, ["robust.stale_timeout"], ">= 0"),
    ("robust-plane-gamma", {"robust.plane_gamma": -0.5}, ["robust.plane_gamma"], ">= 0"),
    ("robust-plane-age", {"robust.plane_age": -0.1}, ["robust.plane_age"], ">= 0"),
    ("robust-guard-horizon", {"robust.guard_horizon": -0.1}, ["robust.guard_horizon"], ">= 0"),
    ("robust-escape-horizon", {"robust.escape_horizon": float("nan")},
     ["robust.escape_horizon"], ">= 0"),
    ("robust-bool", {"robust.inflate": 1}, ["robust.inflate"], "true or false"),
    ("robust-guard-reversals", {"robust.guard_reversals": "yes"}, ["robust.guard_reversals"],
     "true or false"),
    ("sim-dt", {"sim.dt": 0}, ["sim.dt"], "> 0"),
    ("sim-control-period-short", {"sim.control_period": 0.005}, ["sim.control_period"],
     ">= dt"),
    ("sim-control-period-multiple", {"sim.control_period": 0.015}, ["sim.control_period"],
     "multiple"),
    ("sim-duration", {"sim.duration": 0}, ["sim.duration"], "> 0"),
    # finite but endless: 1e308 s overflowed the step count (found by fuzzing)
    ("sim-duration-endless", {"sim.duration": 1e308}, ["sim.duration"], "steps of dt"),
    ("sim-dt-tiny", {"sim.dt": 1e-300}, ["sim.duration", "sim.control_period",
                                         "sim.record_every"], "steps of dt"),
    ("sim-control-period-huge", {"sim.control_period": 1e308, "sim.duration": 1e308},
     ["sim.duration", "sim.control_period"], "steps of dt"),
    ("start-far", {"agents.0.start": [1e308, 0.0, 0.0]}, ["agents[0].start"], "within"),
    ("goal-far", {"agents.0.goal": [0.0, -2e5]}, ["agents[0].goal"], "within"),
    ("b-spinning", {"agents.2.turn_rate": 1e4}, ["agents[2].turn_rate"], "rad/s"),
    ("start-spun", {"agents.0.start": [0.0, 0.0, 1e308]}, ["agents[0].start"], "theta"),
    ("obstacle-far", {"obstacles.0.center": [3e6, 0.0]}, ["obstacles[0].center"], "within"),
    ("obstacle-huge", {"obstacles.0.radius": 1e300}, ["obstacles[0].radius"], "<= 1e+05"),
    ("sim-record-every-huge", {"sim.record_every": 1e308}, ["sim.record_every"], "steps of dt"),
    ("sim-control-period-long", {"sim.control_period": 200.0}, ["sim.control_period"],
     "sim.duration"),
    ("sim-duration-bool", {"sim.duration": True}, ["sim.duration"], "number"),
    ("sim-duration-inf", {"sim.duration": INF}, ["sim.duration"], "finite"),
    ("sim-duration-huge-int", {"sim.duration": 10**400}, ["sim.duration"], "finite"),
    ("sim-goal-tolerance", {"sim.goal_tolerance": -0.1}, ["sim.goal_tolerance"], "> 0"),
    ("sim-record-every", {"sim.record_every": 0.001}, ["sim.record_every"], ">= dt"),
    ("sim-seed-float", {"sim.seed": 1.5}, ["sim.seed"], "integer"),
    ("sim-seed-bool", {"sim.seed": True}, ["sim.seed"], "integer"),
    ("sim-seed-negative", {"sim.seed": -1}, ["sim.seed"], ">= 0"),
    ("channel-delay", {"channel.delay": -0.1}, ["channel.delay"], ">= 0"),
    ("channel-delay-type", {"channel.delay": "1s"}, ["channel.delay"], "number"),
    ("channel-jitter", {"channel.jitter": -0.1}, ["channel.jitter"], ">= 0"),
    ("channel-loss", {"channel.loss": 1.5}, ["channel.loss"], "probability"),
    ("channel-loss-nan", {"channel.loss": NAN}, ["channel.loss"], "finite"),
    ("channel-range", {"channel.range": 0}, ["channel.range"], "> 0"),
    ("burst-probability", {"channel.burst": {"p_good_bad": 1.5, "p_bad_good": 0.3}},
     ["channel.burst.p_good_bad"], "probability"),
    ("burst-loss-bad", {"channel.burst": {"p_good_bad": 0.1, "p_bad_good": 0.3,
                                          "loss_bad": -0.5}},
     ["channel.burst.loss_bad"], "probability"),
    ("burst-required", {"channel.burst": {"p_good_bad": 0.1}}, ["channel.burst.p_bad_good"],
     "required"),
    ("burst-type", {"channel.burst": 0.3}, ["channel.burst"], "table"),
    ("net-fleet", {"net.fleet": "Bad Fleet"}, ["net.fleet"], "[a-z0-9_-]+"),
    ("net-cell-small", {"net.cell": 1.0}, ["net.cell"], "R_c"),
    ("net-cell-negative", {"net.cell": -1.0}, ["net.cell"], ">= 0"),
    ("agents-empty", {"agents": [], "faults": []}, ["agents"], "at least one agent"),
    ("agents-missing", {"agents": DELETE, "faults": []}, ["agents"], "at least one agent"),
    ("agents-type", {"agents": {"id": "a01"}}, ["agents"], "array"),
    ("agents-no-class-a", {"agents": [BASE["agents"][2]], "faults": []}, ["agents"],
     "class-A"),
    ("agent-type", {"agents.1": 3}, ["agents[1]"], "table"),
    ("agent-id-required", {"agents.1.id": DELETE}, ["agents[1].id"], "required"),
    ("agent-id-pattern", {"agents.1.id": "A 2"}, ["agents[1].id"], "[a-z0-9_-]+"),
    ("agent-id-duplicate", {"agents.1.id": "a01"}, ["agents[1].id"], "duplicate"),
    ("agent-class", {"agents.0.class": "C"}, ["agents[0].class"], '"A" or "B"'),
    ("agent-class-required", {"agents.0.class": DELETE}, ["agents[0].class"], "required"),
    ("agent-start-required", {"agents.0.start": DELETE}, ["agents[0].start"], "required"),
    ("agent-start-length", {"agents.0.start": [0, 0]}, ["agents[0].start"], "[x, y, theta]"),
    ("agent-start-type", {"agents.0.start": [0, "0", 0]}, ["agents[0].start"], "[x, y, theta]"),
    ("agent-start-inf", {"agents.0.start": [INF, 0, 0]}, ["agents[0].start"], "finite"),
    ("agent-start-huge-int", {"agents.0.start": [10**400, 0, 0]}, ["agents[0].start"],
     "finite"),
    ("agent-starts-close", {"agents.1.start": [0.5, 0.2, 0]}, ["agents[0].start"], "d_m"),
    ("agent-starts-close-a-b", {"agents.2.start": [0.3, 3.3, 0]}, ["agents[1].start"], "d_m"),
    ("agent-goals-close", {"agents.1.goal": [5.2, 0.9]}, ["agents[0].goal"], "d_m"),
    ("agent-goal-required", {"agents.0.goal": DELETE}, ["agents[0].goal"], "required"),
    ("agent-goal-length", {"agents.0.goal": [1]}, ["agents[0].goal"], "[x, y]"),
    ("agent-goal-nan", {"agents.0.goal": [1, NAN]}, ["agents[0].goal"], "finite"),
    ("agent-a-speed", {"agents.0.speed": 0.2}, ["agents[0].speed"], "class-B"),
    ("agent-a-turn-rate", {"agents.0.turn_rate": 0.1}, ["agents[0].turn_rate"], "class-B"),
    ("agent-b-speed-high", {"agents.2.speed": 1.5}, ["agents[2].speed"], "u_max"),
    ("agent-b-speed-negative", {"agents.2.speed": -0.1}, ["agents[2].speed"], ">= 0"),
    ("agent-b-turn-rate-type", {"agents.2.turn_rate": "fast"}, ["agents[2].turn_rate"],
     "number"),
    ("start-in-obstacle-zone", {"obstacles.0.center": [0.2, 0.8]}, ["agents[0].start"],
     "zone"),
    ("goal-in-obstacle-zone", {"obstacles.0.center": [5.0, 0.0]}, ["agents[0].goal"], "zone"),
    ("obstacle-type", {"obstacles.0": "x"}, ["obstacles[0]"], "table"),
    ("obstacles-type", {"obstacles": {"center": [0, 0]}}, ["obstacles"], "array"),
    ("obstacle-center", {"obstacles.0.center": [1, 2, 3]}, ["obstacles[0].center"], "[x, y]"),
    ("obstacle-center-required", {"obstacles.0.center": DELETE}, ["obstacles[0].center"],
     "required"),
    ("obstacle-radius", {"obstacles.0.radius": 0}, ["obstacles[0].radius"], "> 0"),
    ("obstacle-radius-required", {"obstacles.0.radius": DELETE}, ["obstacles[0].radius"],
     "required"),
    ("obstacle-blend", {"obstacles.0.blend": 0.0}, ["obstacles[0].blend"], "> 0"),
    ("obstacles-overlap-16", {"obstacles.1.center": [2.5, -1.5]}, ["obstacles[0]"], "(16)"),
    ("fault-type", {"faults.0": 1}, ["faults[0]"], "table"),
    ("fault-at", {"faults.0.at": -1}, ["faults[0].at"], ">= 0"),
    ("fault-at-required", {"faults.0.at": DELETE}, ["faults[0].at"], "required"),
    ("fault-kind", {"faults.0.kind": "explode"}, ["faults[0].kind"], "unknown fault kind"),
    ("fault-target-unknown", {"faults.0.targets": ["a99"]}, ["faults[0].targets"],
     "unknown agent"),
    ("fault-target-class-b", {"faults.0.targets": ["b01"]}, ["faults[0].targets"], "class-B"),
    ("fault-targets-empty", {"faults.0.targets": []}, ["faults[0].targets"], "at least one"),
    ("fault-targets-type", {"faults.0.targets": "a01"}, ["faults[0].targets"], "array"),
    ("fault-targets-twice", {"faults.0.targets": ["a01", "a01"]}, ["faults[0].targets"],
     "twice"),
    ("fault-duration-not-allowed", {"faults.0.kind": "kill"}, ["faults[0].duration"],
     "no duration"),
    ("fault-duration-positive", {"faults.0.duration": 0}, ["faults[0].duration"], "> 0"),
    ("fault-channel-required", {"faults.0.kind": "degrade"}, ["faults[0].channel"],
     "required"),
    ("fault-channel-not-allowed", {"faults.0.channel": {"loss": 0.5}}, ["faults[0].channel"],
     "only 'degrade'"),
    ("fault-channel-empty", {"faults.0.kind": "degrade", "faults.0.channel": {}},
     ["faults[0].channel"], "at least one"),
    ("fault-channel-value", {"faults.0.kind": "degrade", "faults.0.channel": {"loss": 2}},
     ["faults[0].channel.loss"], "probability"),
    ("fault-channel-burst", {"faults.0.kind": "degrade",
                             "faults.0.channel": {"burst": {"p_good_bad": 0.1}}},
     ["faults[0].channel.burst.p_bad_good"], "required"),
]


@pytest.mark.parametrize(("changes", "paths", "word"), [r[1:] for r in RULES],
                         ids=[r[0] for r in RULES])
def test_validation_rule(changes, paths, word):
    found = problems(changes)
    assert [p for p, _ in found] == paths
    assert word in found[0][1]


def test_base_is_valid():
    parse_scenario(base())


def test_pair_problems_name_both_sides():
    (path, msg), = problems({"agents.1.start": [0.5, 0.2, 0]})
    assert path == "agents[0].start" and "'a01'" in msg and "'a02'" in msg
    (path, msg), = problems({"obstacles.1.center": [2.5, -1.5]})
    assert path == "obstacles[0]"
    assert msg.startswith("zones of obstacles[0] and obstacles[1] overlap (16)")


def test_all_problems_are_collected():
    found = problems({
        "params.rho": NAN,
        "sim.dt": -1,
        "channel.loss": 2,
        "channel.burst": {"p_good_bad": 0.1},
        "agents.0.start": [0, 0],
        "agents.1.id": "BAD",
        "obstacles.1.radius": 0,
        "faults.0.kind": "explode",
        "bogus": 1,
    })
    assert sorted(p for p, _ in found) == sorted([
        "bogus", "params.rho", "sim.dt", "channel.loss", "channel.burst.p_bad_good",
        "agents[0].start", "agents[1].id", "obstacles[1].radius", "faults[0].kind",
    ])


def test_error_str_lists_every_problem():
    err = ScenarioError([("sim.dt", "must be > 0"), ("agents", "needs one")])
    assert str(err) == "sim.dt: must be > 0\nagents: needs one"
    assert err.problems == [("sim.dt", "must be > 0"), ("agents", "needs one")]


def test_not_a_table():
    with pytest.raises(ScenarioError) as info:
        parse_scenario([1, 2])  # type: ignore[arg-type]
    assert info.value.problems[0][0] == "<dict>"


# ----------------------------------------------------------------------------
# Unknown keys
# ----------------------------------------------------------------------------

UNKNOWN = [
    ("top", "nmae", "nmae", "name"),
    ("params", "params.rhoo", "params.rhoo", "rho"),
    ("robust", "robust.stale_timout", "robust.stale_timout", "stale_timeout"),
    ("sim", "sim.durration", "sim.durration", "duration"),
    ("channel", "channel.los", "channel.los", "loss"),
    ("burst", "channel.burst.loss_bda", "channel.burst.loss_bda", "loss_bad"),
    ("net", "net.fleeet", "net.fleeet", "fleet"),
    ("agent", "agents.0.gaol", "agents[0].gaol", "goal"),
    ("obstacle", "obstacles.0.raduis", "obstacles[0].raduis", "radius"),
    ("fault", "faults.0.targts", "faults[0].targts", "targets"),
    ("fault-channel", "faults.0.channel.dealy", "faults[0].channel.dealy", "delay"),
]


@pytest.mark.parametrize(("key", "path", "suggestion"), [u[1:] for u in UNKNOWN],
                         ids=[u[0] for u in UNKNOWN])
def test_unknown_key_rejected_with_suggestion(key, path, suggestion):
    changes: dict[str, object] = {key: 1}
    if key.startswith("channel.burst."):
        changes = {"channel.burst": {"p_good_bad": 0.1, "p_bad_good": 0.3, "loss_bda": 1}}
    if key.startswith("faults.0.channel."):
        changes = {"faults.0.kind": "degrade", "faults.0.channel": {"loss": 0.1, "dealy": 1}}
    (found_path, msg), = problems(changes)
    assert found_path == path
    assert f"did you mean {suggestion!r}" in msg


def test_unknown_key_without_close_match_lists_known_keys():
    (path, msg), = problems({"sim.zzzz": 1})
    assert path == "sim.zzzz"
    assert "known keys" in msg and "control_period" in msg


# ----------------------------------------------------------------------------
# --set overrides
# ----------------------------------------------------------------------------


def test_override_numbers():
    s = load_scenario("circle", ["channel.loss=0.3", "sim.duration=60", "sim.seed=7",
                                 "params.d_c=1.25"])
    assert (s.channel.loss, s.sim.duration, s.sim.seed, s.params.d_c) == (0.3, 60.0, 7, 1.25)


def test_override_table_and_created_table():
    s = load_scenario("circle", ["channel.burst={p_good_bad = 0.02, p_bad_good = 0.3}"])
    assert s.channel.burst == BurstConfig(0.02, 0.3)
    s = load_scenario("circle", ["channel.burst.p_good_bad=0.1", "channel.burst.p_bad_good=0.5"])
    assert s.channel.burst == BurstConfig(0.1, 0.5)
    with pytest.raises(ScenarioError) as info:
        load_scenario("circle", ["channel.burst.p_good_bad=0.1"])
    assert [p for p, _ in info.value.problems] == ["channel.burst.p_bad_good"]


def test_override_array_of_tables_by_index_and_id():
    s = load_scenario("circle", ["agents.0.start=[4.9, 0.1, 3.1]", "agents.a02.goal=[-3, -3]"])
    assert s.agents[0].start == (4.9, 0.1, 3.1)
    assert s.agents[1].id == "a02" and s.agents[1].goal[:2] == (-3.0, -3.0)
    s = load_scenario("paper-static", ["obstacles.0.radius=0.02"])
    assert s.obstacles[0].radius == 0.02


def test_override_string_fallback():
    s = load_scenario("circle", ["name=my run", "net.fleet=lab-2"])
    assert s.name == "my run" and s.net.fleet == "lab-2"


def test_override_applies_before_validation():
    with pytest.raises(ScenarioError) as info:
        load_scenario("circle", ["sim.dt=0"])
    assert [p for p, _ in info.value.problems] == ["sim.dt"]


OVERRIDE_ERRORS = [
    ("unknown", "channel.los=0.3", "channel.los", "did you mean 'loss'"),
    ("unknown-top", "nmae=x", "nmae", "did you mean 'name'"),
    ("unknown-in-entry", "agents.0.gaol=[1, 1]", "agents.0.gaol", "did you mean 'goal'"),
    ("missing-index", "agents.99.start=[0, 0, 0]", "agents.99.start", "no entry agents[99]"),
    ("unknown-id", "agents.zz.goal=[0, 0]", "agents.zz.goal", "no agent with id 'zz'"),
    ("obstacle-by-name", "obstacles.first.radius=1", "obstacles.first.radius", "by index",
     "paper-static"),
    ("missing-array", "obstacles.0.radius=1", "obstacles.0.radius", "no obstacles"),
    ("into-value", "sim.duration.x=1", "sim.duration.x", "not a table"),
    ("no-equals", "channel.loss", "channel.loss", "KEY=VALUE"),
    ("empty-segment", "channel..loss=1", "channel..loss=1", "KEY=VALUE"),
]


@pytest.mark.parametrize(("item", "path", "word", "scenario"),
                         [(*e[1:], "circle")[:4] for e in OVERRIDE_ERRORS],
                         ids=[e[0] for e in OVERRIDE_ERRORS])
def test_override_errors(item, path, word, scenario):
    with pytest.raises(ScenarioError) as info:
        load_scenario(scenario, [item])
    (found_path, msg), = info.value.problems
    assert found_path == path
    assert word in msg


def test_apply_overrides_does_not_touch_its_input():
    data = base()
    out = apply_overrides(data, ["agents.a01.goal=[1, 2]", "channel.loss=0.5"])
    assert data == BASE
    assert out["agents"][0]["goal"] == [1, 2] and out["channel"] == {"loss": 0.5}


def test_override_value_that_is_not_one_toml_value_stays_text():
    out = apply_overrides({}, ["name=1\nx = 2"])
    assert out == {"name": "1\nx = 2"}


# ----------------------------------------------------------------------------
# Round trip
# ----------------------------------------------------------------------------


def _plain(v: object) -> bool:
    if isinstance(v, dict):
        return all(isinstance(k, str) and _plain(x) for k, x in v.items())
    if isinstance(v, list):
        return all(_plain(x) for x in v)
    return isinstance(v, (str, int, float, bool))


@pytest.mark.parametrize("name", BUNDLED)
def test_to_dict_round_trips_bundled(name):
    s = load_scenario(name)
    d = s.to_dict()
    assert _plain(d)
    assert parse_scenario(d, s.source) == s


def test_to_dict_round_trips_everything():
    data = base()
    data["channel"] = {"delay": 0.1, "range": 2.0,
                       "burst": {"p_good_bad": 0.02, "p_bad_good": 0.3}}
    data["agents"][2]["turn_rate"] = 0.2
    data["faults"].append({"at": 3, "kind": "degrade", "targets": ["a01", "a02"],
                           "duration": 1.5,
                           "channel": {"loss": 0.5, "burst": {"p_good_bad": 0.1,
                                                              "p_bad_good": 0.2}}})
    s = parse_scenario(data, "x.toml")
    assert s.channel.burst == BurstConfig(0.02, 0.3)
    assert s.faults[1].channel == {"loss": 0.5, "burst": {"p_good_bad": 0.1, "p_bad_good": 0.2}}
    d = s.to_dict()
    assert _plain(d)
    assert "range" in d["channel"] and "goal" not in d["agents"][2]
    assert "speed" not in d["agents"][0]
    assert parse_scenario(d, "x.toml") == s


# ----------------------------------------------------------------------------
# Files
# ----------------------------------------------------------------------------

MINIMAL_TOML = """
name = "tiny"
[[agents]]
id = "a01"
class = "A"
start = [0.0, 0.0, 0.0]
goal = [1.0, 0.0]
"""


def test_load_from_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(MINIMAL_TOML)
    s = load_scenario(path, ["sim.duration=5"])
    assert (s.name, s.source, s.sim.duration) == ("tiny", str(path), 5.0)
    assert load_scenario(str(path)).source == str(path)


def test_name_defaults_to_file_stem(tmp_path):
    path = tmp_path / "stem-name.toml"
    path.write_text(MINIMAL_TOML.replace('name = "tiny"', ""))
    assert load_scenario(path).name == "stem-name"


def test_existing_file_wins_over_bundled_name(tmp_path, monkeypatch):
    (tmp_path / "circle").write_text(MINIMAL_TOML)
    monkeypatch.chdir(tmp_path)
    assert load_scenario("circle").name == "tiny"


def test_unreadable_file_names_it(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(missing)
    (path, msg), = info.value.problems
    assert path == str(missing) and "cannot read" in msg
    assert str(missing) in str(info.value)
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "dir.toml/")  # a directory-like path that does not exist
    assert info.value.problems[0][0].endswith("dir.toml")


def test_toml_syntax_error_names_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("name = \n[sim\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    (found, msg), = info.value.problems
    assert found == str(path) and "TOML syntax error" in msg and "line 1" in msg


def test_integer_too_long_for_python_names_the_file(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text("[sim]\nseed = " + "1" * 5000 + "\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.problems[0][0] == str(path)


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.problems[0][0] == str(path)


def test_a_byte_order_mark_and_crlf_lines_are_read(tmp_path):
    """What Windows editors write: a UTF-8 BOM and CRLF line ends."""
    text = load_scenario("circle").to_dict()
    path = tmp_path / "windows.toml"
    path.write_bytes(b"\xef\xbb\xbf" + b'name = "win"\r\n[sim]\r\nduration = 3.0\r\n'
                     + "".join(f'[[agents]]\r\nid = "{a["id"]}"\r\nclass = "A"\r\n'
                               f'start = {a["start"]}\r\ngoal = {a["goal"]}\r\n'
                               for a in text["agents"]).encode())
    sc = load_scenario(path)
    assert sc.name == "win" and len(sc.class_a) == 8 and sc.sim.duration == 3.0


def test_unknown_bundled_name_lists_the_bundled_ones():
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper-21")
    (path, msg), = info.value.problems
    assert path == "scenario"
    assert all(name in msg for name in BUNDLED)


def test_advisories_name_a_turn_rate_below_the_validated_one_near_class_b():
    from protocol.scenario import advisories

    for name in bundled_scenarios():
        assert advisories(load_scenario(name)) == [], name
    notes = advisories(load_scenario("paper-20-classB", ["params.omega_max=2.5"]))
    assert [p for p, _ in notes] == ["params.omega_max"]
    assert notes[0][1].startswith("2.5 rad/s with class-B agents")
    # without class-B there is nothing to turn away from: class-A crowds arrive at 2 rad/s
    assert advisories(load_scenario("paper-20", ["params.omega_max=2.0"])) == []
    assert advisories(load_scenario("paper-20-classB", ["params.omega_max=10.0"])) == []


def test_check_scenario(tmp_path):
    assert check_scenario("circle") == []
    assert [p for p, _ in check_scenario("circle", ["sim.duration=-1"])] == ["sim.duration"]
    path = tmp_path / "bad.toml"
    path.write_text(MINIMAL_TOML + "\n[sim]\ndt = nan\nseed = 2.5\n")
    assert [p for p, _ in check_scenario(path)] == ["sim.dt", "sim.seed"]

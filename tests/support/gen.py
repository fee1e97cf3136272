"""Seeded generators of feasible random scenarios, for property tests and sweeps."""

from __future__ import annotations

import math

import numpy as np

from protocol.scenario import Scenario, parse_scenario

PARAMS = {"rho": 0.4, "rho_eps": 0.0, "d_m": 0.8, "d_r": 1.0, "d_c": 1.2, "R_c": 1.25,
          "epsilon": 0.05, "epsilon_i": 0.5, "k_u": 0.5, "k_omega": 2.5, "u_max": 1.0,
          "omega_max": 10.0}


def _spread(rng, n, lo, hi, min_gap, tries=20000):
    pts = []
    for _ in range(tries):
        if len(pts) == n:
            break
        p = rng.uniform(lo, hi, size=2)
        if all(math.dist(p, q) >= min_gap for q in pts):
            pts.append(p)
    if len(pts) < n:
        raise RuntimeError("could not place points")
    return pts


def _towards_goals(rng, starts, goals) -> list[dict]:
    """Class-A agents a00, a01, ... from ``starts`` to ``goals``, each start heading
    at its goal ± 0.2 rad (normal, drawn from ``rng`` in agent order)."""
    agents = []
    for k, (s, g) in enumerate(zip(starts, goals, strict=True)):
        th = math.atan2(g[1] - s[1], g[0] - s[0]) + rng.normal(0, 0.2)
        agents.append({"id": f"a{k:02d}", "class": "A", "start": [float(s[0]), float(s[1]), th],
                       "goal": [float(g[0]), float(g[1])]})
    return agents


def random_crossing(seed: int, n: int = 12, size: float = 10.0, n_b: int = 0,
                    duration: float = 120.0, control_period: float = 0.05,
                    channel: dict | None = None) -> Scenario:
    """Starts on one side of a square, goals spread over the other: dense crossings."""
    rng = np.random.default_rng(seed)
    # the area grows with n so that goals 2.6 m apart always fit
    size = max(size, 2.6 * math.sqrt(n) * 1.25)
    starts = _spread(rng, n, -size / 2, size / 2, 1.3)
    goals = _spread(rng, n, -size / 2, size / 2, 2.6)
    agents = _towards_goals(rng, starts, goals)
    for k in range(n_b):
        # Class-B traffic enters from outside the crowd and drives through it,
        # each on its own line (not all through one point).
        a = 2 * math.pi * (k + rng.uniform(0.2, 0.8)) / n_b
        s = ((size / 2 + 2.5) * math.cos(a), (size / 2 + 2.5) * math.sin(a))
        aim = rng.uniform(-size / 4, size / 4, 2)
        th = math.atan2(aim[1] - s[1], aim[0] - s[0])
        agents.append({"id": f"b{k:02d}", "class": "B", "start": [float(s[0]), float(s[1]), th],
                       "speed": float(rng.uniform(0.1, 0.3)), "turn_rate": 0.0})
    # goals must not sit on top of each other or of starts of others (validator checks)
    data = {"name": f"random-{seed}", "params": dict(PARAMS),
            "sim": {"dt": 0.01, "control_period": control_period, "duration": duration,
                    "seed": seed, "goal_tolerance": 0.1},
            "channel": channel or {}, "agents": agents}
    return parse_scenario(data, source=f"random:{seed}")


def dense_crossing(seed: int, n: int = 20, size: float = 10.0, goal_gap: float = 1.3,
                   duration: float = 200.0, channel: dict | None = None) -> Scenario:
    """Starts and goals drawn over one fixed square (starts 1.3 m apart, goals
    ``goal_gap`` apart, each start heading at its goal ± 0.2 rad): unlike
    ``random_crossing`` the square does not grow with ``n``, so parked agents
    stand closer together than the 2 d_c a field (19) needs to pass between them."""
    rng = np.random.default_rng(seed)
    starts = _spread(rng, n, -size / 2, size / 2, 1.3)
    goals = _spread(rng, n, -size / 2, size / 2, goal_gap)
    agents = _towards_goals(rng, starts, goals)
    data = {"name": f"dense-{seed}", "params": dict(PARAMS),
            "sim": {"dt": 0.01, "control_period": 0.05, "duration": duration, "seed": seed,
                    "goal_tolerance": 0.1},
            "channel": channel or {}, "agents": agents}
    return parse_scenario(data, source=f"dense:{seed}")


def perturbed_circle(seed: int, n: int = 10, radius: float = 6.0, duration: float = 150.0,
                     channel: dict | None = None) -> Scenario:
    rng = np.random.default_rng(seed)
    agents = []
    for k in range(n):
        a = 2 * math.pi * k / n + rng.normal(0, 0.02)
        jx, jy, kx, ky = rng.normal(0, 0.05, 4)
        s = (radius * math.cos(a) + jx, radius * math.sin(a) + jy)
        g = (-radius * math.cos(a) + kx, -radius * math.sin(a) + ky)
        agents.append({"id": f"a{k:02d}", "class": "A", "start": [s[0], s[1], a + math.pi],
                       "goal": [g[0], g[1]]})
    data = {"name": f"circle-{seed}", "params": dict(PARAMS),
            "sim": {"dt": 0.01, "control_period": 0.05, "duration": duration, "seed": seed},
            "channel": channel or {}, "agents": agents}
    return parse_scenario(data, source=f"circle:{seed}")



def circling_class_b(seed: int, n: int = 12, radius: float = 8.0, n_b: int = 2,
                     duration: float = 200.0, channel: dict | None = None) -> Scenario:
    """A perturbed circle swap of ``n`` class-A agents on a circle of ``radius``,
    crossed by ``n_b`` class-B that never leave: each circles (``turn_rate`` =
    ±speed / r) at 0.1-0.3 m/s on a circle of r = 1-3 m centred within 3 m of
    the middle, where the class-A paths cross. Class-A agents predict a class-B
    along its sensed velocity, a straight line; these bend by up to 0.3 rad/s."""
    rng = np.random.default_rng(6000 + seed)
    agents = []
    for k in range(n):
        a = 2 * math.pi * k / n + rng.normal(0, 0.02)
        jx, jy, kx, ky = rng.normal(0, 0.04, 4)
        agents.append({"id": f"a{k:02d}", "class": "A",
                       "start": [radius * math.cos(a) + jx, radius * math.sin(a) + jy, a + math.pi],
                       "goal": [-radius * math.cos(a) + kx, -radius * math.sin(a) + ky]})
    starts = []
    while len(starts) < n_b:  # a class-B start 1 m clear of the others', drawn again if not
        speed = float(rng.uniform(0.1, 0.3))
        r = float(rng.uniform(1.0, 3.0))
        cx, cy = rng.uniform(-3.0, 3.0, 2)
        ph = float(rng.uniform(-math.pi, math.pi))
        turn = float(rng.choice([-1.0, 1.0]))
        s = (float(cx + r * math.cos(ph)), float(cy + r * math.sin(ph)))
        if all(math.dist(s, q) >= 1.0 for q in starts):
            starts.append(s)
            agents.append({"id": f"b{len(starts) - 1:02d}", "class": "B",
                           "start": [s[0], s[1], ph + turn * math.pi / 2],
                           "speed": speed, "turn_rate": turn * speed / r})
    data = {"name": f"circling-b-{seed}", "params": dict(PARAMS),
            "sim": {"dt": 0.01, "control_period": 0.05, "duration": duration, "seed": seed,
                    "goal_tolerance": 0.1},
            "channel": channel or {}, "agents": agents}
    return parse_scenario(data, source=f"circling-b:{seed}")

def obstacle_crossing(seed: int, n: int = 8, n_obstacles: int = 4, tries: int = 200,
                      channel: dict | None = None) -> Scenario:
    """``n`` class-A agents on a 7 m circle crossing to the far side (goals ± 0.3 m)
    through ``n_obstacles`` obstacles of radius 0.3-0.8 m (blend 0.3 m) drawn within
    3 m of the centre, where they all meet; fields breaking (16) are drawn again."""
    return _through_obstacles(np.random.default_rng(seed), "obstacle-crossing", seed, n,
                              n_obstacles, (0.3, 0.8), 3.0, 7.0, 0.05, 0.3, 0.0, tries, channel)


def obstacle_field(seed: int, n: int = 6, n_obstacles: int = 6,
                   radius: tuple[float, float] = (0.2, 0.5), spread: float = 4.0,
                   ring: float = 6.0, tries: int = 500,
                   channel: dict | None = None) -> Scenario:
    """``n`` class-A agents on a circle of radius ``ring`` crossing to the far side
    (goals ± 0.5 m, start headings ± 0.3 rad) through ``n_obstacles`` obstacles of
    the given radius range (blend 0.3 m) scattered over the square ±``spread``, so
    that some goals lie in an obstacle's blending zone; fields breaking (16) are
    drawn again."""
    return _through_obstacles(np.random.default_rng(5000 + seed), "obstacle-field", seed, n,
                              n_obstacles, radius, spread, ring, 0.1, 0.5, 0.3, tries, channel)


def _through_obstacles(rng: np.random.Generator, name: str, seed: int, n: int,
                       n_obstacles: int, radius: tuple[float, float], spread: float,
                       ring: float, bearing_sd: float, goal_sd: float, heading_sd: float,
                       tries: int, channel: dict | None) -> Scenario:
    """Agents on a circle of radius ``ring`` crossing to the far side through
    obstacles (blend 0.3 m) drawn over the square ±``spread``: the first draw that
    the validator accepts. Bearings, goals and start headings get normal noise of
    the given spreads (no draw at all for a spread of 0)."""
    from protocol.scenario import ScenarioError

    for _ in range(tries):
        obstacles = [{"center": [float(v) for v in rng.uniform(-spread, spread, 2)],
                      "radius": float(rng.uniform(*radius)), "blend": 0.3}
                     for _ in range(n_obstacles)]
        agents = []
        for k in range(n):
            a = 2 * math.pi * k / n + rng.normal(0, bearing_sd)
            s = (ring * math.cos(a), ring * math.sin(a))
            g = (-ring * math.cos(a) + rng.normal(0, goal_sd),
                 -ring * math.sin(a) + rng.normal(0, goal_sd))
            th = a + math.pi
            if heading_sd:
                th += rng.normal(0, heading_sd)
            agents.append({"id": f"a{k:02d}", "class": "A", "start": [s[0], s[1], th],
                           "goal": [g[0], g[1]]})
        data = {"name": f"{name}-{seed}", "params": dict(PARAMS),
                "sim": {"dt": 0.01, "control_period": 0.05, "duration": 200.0, "seed": seed,
                        "goal_tolerance": 0.1},
                "channel": channel or {}, "agents": agents, "obstacles": obstacles}
        try:
            return parse_scenario(data, source=f"{name}:{seed}")
        except ScenarioError:
            continue
    raise RuntimeError(f"no feasible {name.replace('-', ' ')} for seed {seed} in {tries} tries")


def random_obstacle_field(seed: int, tries: int = 200) -> Scenario:
    """One class-A agent crossing a field of 4-9 static obstacles at the scale of
    the bundled paper-static (ϱ = 2 cm), with a random goal heading; fields
    that break the zone condition (16) or overlap the start or goal are drawn
    again (the scenario validator decides)."""
    from protocol.scenario import ScenarioError, load_scenario

    base = load_scenario("paper-static").to_dict()
    rng = np.random.default_rng(seed)
    for _ in range(tries):
        d = dict(base)
        n = int(rng.integers(4, 10))
        d["obstacles"] = [{"center": [float(rng.uniform(-0.3, 0.25)),
                                      float(rng.uniform(-0.45, 0.45))],
                           "radius": float(rng.uniform(0.02, 0.04)), "blend": 0.02}
                          for _ in range(n)]
        a = dict(d["agents"][0])
        a["start"] = [float(rng.uniform(-0.6, -0.4)), float(rng.uniform(-0.4, 0.4)),
                      float(rng.uniform(-math.pi, math.pi))]
        a["goal"] = [float(rng.uniform(0.3, 0.6)), float(rng.uniform(-0.4, 0.4)),
                     float(rng.uniform(-math.pi, math.pi))]
        d["agents"] = [a]
        d["name"] = f"obstacles-{seed}"
        try:
            return parse_scenario(d, source=f"random-obstacles:{seed}")
        except ScenarioError:
            continue
    raise RuntimeError(f"no feasible obstacle field for seed {seed} in {tries} tries")


def perturbed_starts(sc: Scenario, seed: int, dxy: float = 0.02, dtheta: float = 0.02) -> Scenario:
    """``sc`` with every class-A start pose moved by up to ±``dxy`` m and ±``dtheta``
    rad (uniform, seeded): whether a scenario's outcome survives tiny changes."""
    rng = np.random.default_rng(seed)
    d = sc.to_dict()
    for a in d["agents"]:
        if a["class"] == "A":
            x, y, th = a["start"]
            ox, oy = rng.uniform(-dxy, dxy, size=2)
            a["start"] = [float(x + ox), float(y + oy), float(th + rng.uniform(-dtheta, dtheta))]
    return parse_scenario(d, sc.source)

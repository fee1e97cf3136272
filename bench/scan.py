"""``python -m bench.scan``: scenario families drawn independently of tests/support/gen.py,
in the style of the acceptance checks, each written as TOML text and read back the
way ``zfleet sim FILE`` reads a file; one JSON line per run on standard output.

    python -m bench.scan FAMILY[,FAMILY...] FIRST_SEED COUNT [CHANNEL[,CHANNEL...]]

Channels: ``ideal``; ``mid`` (0.2 s delay, 0.05 s jitter, 30 % loss); ``bad`` (0.3 s,
0.1 s, 50 % loss and Gilbert-Elliott bursts). A draw the validator refuses (two
starts too near, say) is reported as ``infeasible`` and not run: the checks' own
scenarios are feasible. docs/reliability.md §4.5 has what it measured.
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

PARAMS = {"rho": 0.4, "rho_eps": 0.0, "d_m": 0.8, "d_r": 1.0, "d_c": 1.2, "R_c": 1.25,
          "epsilon": 0.05, "epsilon_i": 0.5, "k_u": 0.5, "k_omega": 2.5, "u_max": 1.0,
          "omega_max": 10.0}
CHANNELS: dict[str, dict[str, Any]] = {
    "ideal": {},
    "mid": {"delay": 0.2, "jitter": 0.05, "loss": 0.3},
    "bad": {"delay": 0.3, "jitter": 0.1, "loss": 0.5,
            "burst": {"p_good_bad": 0.02, "p_bad_good": 0.3, "loss_bad": 1.0}},
}
# agents, duration, faults; obstacle fields add their obstacles and parameter overrides
Drawn = tuple[list[dict[str, Any]], float, list[dict[str, Any]]] | tuple[
    list[dict[str, Any]], float, list[dict[str, Any]], list[dict[str, Any]], dict[str, Any]]


_SIM_KEYS = {"dt", "control_period", "duration", "goal_tolerance"}


def _value(v: Any) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(float(v))


def to_toml(name: str, seed: int, drawn: Drawn, channel: dict[str, Any]) -> str:
    agents, duration, faults = drawn[:3]
    obstacles, over = (drawn[3], drawn[4]) if len(drawn) == 5 else ([], {})
    params = {**PARAMS, **{k: v for k, v in over.items() if k not in _SIM_KEYS}}
    sim = {"dt": 0.01, "control_period": 0.05, "duration": duration, "seed": seed,
           "goal_tolerance": 0.1, **{k: v for k, v in over.items() if k in _SIM_KEYS}}
    lines = [f"name = {_value(name)}", "[params]"]
    lines += [f"{k} = {_value(v)}" for k, v in params.items()]
    lines += ["[sim]"] + [f"{k} = {v if k == 'seed' else _value(v)}" for k, v in sim.items()]
    lines += ["[channel]"]
    lines += [f"{k} = {_value(v)}" for k, v in channel.items()]
    for table, rows in (("agents", agents), ("faults", faults), ("obstacles", obstacles)):
        for row in rows:
            lines.append(f"[[{table}]]")
            lines += [f"{k} = {_value(v)}" for k, v in row.items()]
    return "\n".join(lines) + "\n"


def _a(k: int, s, th: float, g) -> dict[str, Any]:
    return {"id": f"a{k:02d}", "class": "A", "start": [s[0], s[1], th], "goal": [g[0], g[1]]}


def _b(k: int, s, th: float, speed: float, turn: float = 0.0) -> dict[str, Any]:
    return {"id": f"b{k:02d}", "class": "B", "start": [s[0], s[1], th], "speed": speed,
            "turn_rate": turn}


def _spread(rng: np.random.Generator, n: int, half: float, gap: float) -> list[tuple]:
    pts: list[tuple] = []
    while len(pts) < n:
        p = tuple(float(v) for v in rng.uniform(-half, half, 2))
        if all(math.dist(p, q) >= gap for q in pts):
            pts.append(p)
    return pts


def _ring(rng: np.random.Generator, n: int, radius: float) -> list[dict[str, Any]]:
    """A perturbed circle swap: starts 4 cm off the circle, goals 4 cm off antipodes."""
    out = []
    for k in range(n):
        a = 2 * math.pi * k / n + rng.normal(0, 0.02)
        jx, jy, kx, ky = (float(v) for v in rng.normal(0, 0.04, 4))
        out.append(_a(k, (radius * math.cos(a) + jx, radius * math.sin(a) + jy), a + math.pi,
                      (-radius * math.cos(a) + kx, -radius * math.sin(a) + ky)))
    return out


def circle_b(seed: int, turning: bool = False) -> Drawn:
    """10-20 agents swapping across a 6-9 m circle, 1-4 class-B at 0.1-0.4 m/s driving
    in from 3 m outside it through the middle (turning by up to 0.08 rad/s)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(10, 21))
    radius = max(1.3 / (2 * math.sin(math.pi / n)), float(rng.uniform(6, 9)))
    agents = _ring(rng, n, radius)
    for k in range(int(rng.integers(1, 5))):
        a = float(rng.uniform(0, 2 * math.pi))
        s = ((radius + 3) * math.cos(a), (radius + 3) * math.sin(a))
        aim = rng.uniform(-2, 2, 2)
        turn = float(rng.uniform(-0.08, 0.08)) if turning else 0.0
        agents.append(_b(k, s, math.atan2(aim[1] - s[1], aim[0] - s[0]),
                         float(rng.uniform(0.1, 0.4)), turn))
    return agents, max(150.0, 2 * radius / 0.25 + 40), []


def ring(seed: int) -> Drawn:
    """8-30 class-A agents swapping across a circle on which they stand 1-2 m apart (at
    least 3 m in radius): the perturbed circle swap with nothing else in it, from sparse
    to as tight as the validator allows. The perturbation of the angles (0.02 rad) puts
    a few neighbouring goals only 0.8-0.9 m apart on the tightest circles."""
    rng = np.random.default_rng(90000 + seed)
    n = int(rng.integers(8, 31))
    radius = max(3.0, float(rng.uniform(1.0, 2.0)) * n / (2 * math.pi))
    return _ring(rng, n, radius), max(150.0, 2 * radius / 0.25 + 60), []


def crowd(seed: int, turning: bool = False, speeds=(0.1, 0.3), n_range=(14, 25),
          b_range=(2, 7), base: int = 1000) -> Drawn:
    """Random crossings (starts 1.3 m, goals 2.6 m apart in a square that grows with n)
    and class-B entering from 3 m outside, each on its own line through the middle half."""
    rng = np.random.default_rng(base + seed)
    n = int(rng.integers(*n_range))
    half = max(10.0, 2.6 * math.sqrt(n) * 1.25) / 2
    starts = _spread(rng, n, half, 1.3)
    goals = _spread(rng, n, half, 2.6)
    agents = [_a(k, s, math.atan2(g[1] - s[1], g[0] - s[0]) + float(rng.normal(0, 0.2)), g)
              for k, (s, g) in enumerate(zip(starts, goals, strict=True))]
    n_b = int(rng.integers(*b_range))
    for k in range(n_b):
        a = 2 * math.pi * (k + rng.uniform(0.2, 0.8)) / n_b
        s = ((half + 3) * math.cos(a), (half + 3) * math.sin(a))
        aim = rng.uniform(-half / 2, half / 2, 2)
        turn = float(rng.choice([-1, 1]) * rng.uniform(0.01, 0.06)) if turning else 0.0
        agents.append(_b(k, s, math.atan2(aim[1] - s[1], aim[0] - s[0]),
                         float(rng.uniform(*speeds)), turn))
    return agents, 200.0, []


def four_way(seed: int, kill: bool = False) -> Drawn:
    """Four streams of 2-5 agents 1.5-2.5 m apart crossing at the origin on lanes
    0-0.5 m right of centre, 0-2 class-B driving in; with ``kill``, one agent killed
    while the streams meet."""
    rng = np.random.default_rng(2000 + seed)
    per = int(rng.integers(2, 6))
    gap = float(rng.uniform(1.5, 2.5))
    off = float(rng.uniform(0.0, 0.5))
    d0 = float(rng.uniform(5, 9))
    agents = []
    for ang in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2):
        c, s = math.cos(ang), math.sin(ang)
        for j in range(per):
            d = d0 + j * gap + float(rng.normal(0, 0.05))
            lat = off + float(rng.normal(0, 0.03))
            far = d0 + 3 + (per - 1 - j) * gap
            start = (-d * c + lat * s, -d * s - lat * c)
            goal = (far * c + lat * s, far * s - lat * c)
            agents.append(_a(len(agents), start, ang + float(rng.normal(0, 0.03)), goal))
    n_b = int(rng.integers(0, 3))
    faults = []
    if kill:
        faults.append({"at": float(rng.uniform(d0 - 3, 2 * d0)), "kind": "kill",
                       "targets": [f"a{int(rng.integers(0, len(agents))):02d}"]})
    for k in range(n_b):
        a = float(rng.uniform(0, 2 * math.pi))
        s = ((d0 + 4) * math.cos(a), (d0 + 4) * math.sin(a))
        agents.append(_b(k, s, math.atan2(-s[1], -s[0]) + float(rng.normal(0, 0.2)),
                         float(rng.uniform(0.1, 0.3))))
    return agents, 200.0, faults


def swap(seed: int) -> Drawn:
    """Two blocks of 2-4 × 2-3 agents, 1.4-2.2 m apart, swapping sides head on."""
    rng = np.random.default_rng(3000 + seed)
    rows, cols = int(rng.integers(2, 5)), int(rng.integers(2, 4))
    gap = float(rng.uniform(1.4, 2.2))
    agents = []
    for side in (-1, 1):
        for r in range(rows):
            for c in range(cols):
                y = (r - (rows - 1) / 2) * gap + float(rng.normal(0, 0.04))
                x = side * (6 + c * gap) + float(rng.normal(0, 0.04))
                g = (-side * (6 + (cols - 1 - c) * gap), y + float(rng.normal(0, 0.1)))
                agents.append(_a(len(agents), (x, y),
                                 (math.pi if side > 0 else 0.0) + float(rng.normal(0, 0.05)), g))
    return agents, 200.0, []


def dense(seed: int) -> Drawn:
    """24-30 agents in an 11-14 m square, starts 1.25 m and goals 1.6 m apart, any heading."""
    rng = np.random.default_rng(4000 + seed)
    n = int(rng.integers(24, 31))
    half = float(rng.uniform(11, 14)) / 2
    starts = _spread(rng, n, half, 1.25)
    goals = _spread(rng, n, half, 1.6)
    return ([_a(k, s, float(rng.uniform(-math.pi, math.pi)), g)
             for k, (s, g) in enumerate(zip(starts, goals, strict=True))], 250.0, [])


def tight(seed: int) -> Drawn:
    """12-24 agents in an 8-11 m square, starts 1 m and goals 0.81-0.9 m apart (the
    validator allows d_m = 0.8 m), any heading: goals beside parked neighbours."""
    rng = np.random.default_rng(95000 + seed)
    n = int(rng.integers(12, 25))
    half = float(rng.uniform(8, 11)) / 2
    starts = _spread(rng, n, half, 1.0)
    goals = _spread(rng, n, half, float(rng.uniform(0.81, 0.9)))
    return ([_a(k, s, float(rng.uniform(-math.pi, math.pi)), g)
             for k, (s, g) in enumerate(zip(starts, goals, strict=True))], 250.0, [])


def loiter(seed: int) -> Drawn:
    """A circle swap of 8-16 agents (7-9 m) with 1-3 class-B circling for good
    (0.1-0.3 m/s on circles of 1-3 m within 3 m of the middle)."""
    rng = np.random.default_rng(5000 + seed)
    n = int(rng.integers(8, 17))
    agents = _ring(rng, n, float(rng.uniform(7, 9)))
    for k in range(int(rng.integers(1, 4))):
        speed, r = float(rng.uniform(0.1, 0.3)), float(rng.uniform(1.0, 3.0))
        c = rng.uniform(-3, 3, 2)
        ph = float(rng.uniform(0, 2 * math.pi))
        sign = float(rng.choice([-1, 1]))
        agents.append(_b(k, (c[0] + r * math.cos(ph), c[1] + r * math.sin(ph)),
                         ph + sign * math.pi / 2, speed, sign * speed / r))
    return agents, 200.0, []


def crowd_kill(seed: int) -> Drawn:
    """``crowd`` with one class-A killed at 5-20 s."""
    agents, duration, _ = crowd(seed)
    rng = np.random.default_rng(9000 + seed)
    n_a = sum(a["class"] == "A" for a in agents)
    return agents, duration, [{"at": float(rng.uniform(5, 20)), "kind": "kill",
                               "targets": [f"a{int(rng.integers(0, n_a)):02d}"]}]


def _feasible(seed: int, draw: Callable[[np.random.Generator], Drawn], tries: int = 500) -> Drawn:
    """The first of ``draw``'s fields that the validator accepts (obstacle zones that
    break (16), or starts and goals inside a zone, are drawn again)."""
    from protocol.scenario import ScenarioError, parse_scenario

    rng = np.random.default_rng(seed)
    for _ in range(tries):
        drawn = draw(rng)
        try:
            parse_scenario(tomllib.loads(to_toml("probe", 0, drawn, {})), "probe")
        except ScenarioError:
            continue
        return drawn
    raise RuntimeError(f"no feasible field for seed {seed} in {tries} tries")


def _obstacles(rng: np.random.Generator, n: int, half: float, radius: tuple[float, float],
               blend: tuple[float, float], rho: float) -> list[dict[str, Any]]:
    """``n`` obstacles over the square ±``half``, each drawn again (up to 100 times)
    until its blending zone, widened by the robot's diameter, clears the others'
    (the validator still has the last word on (16))."""
    out: list[dict[str, Any]] = []
    for _ in range(100 * n):
        if len(out) == n:
            break
        c = [float(v) for v in rng.uniform(-half, half, 2)]
        r, b = float(rng.uniform(*radius)), float(rng.uniform(*blend))
        if all(math.dist(c, o["center"]) >= r + b + o["radius"] + o["blend"] + 2 * rho
               for o in out):
            out.append({"center": c, "radius": r, "blend": b})
    return out


def _lone(seed: int, n: tuple[int, int], half: float, radius: tuple[float, float],
          blend: tuple[float, float], rho: float, x: float, y: float, duration: float,
          over: dict[str, Any]) -> Drawn:
    """One robot from (−x, ±y) to a goal pose at (x, ±y), any headings, through
    n[0] to n[1] − 1 obstacles over the square ±``half``."""
    def draw(rng):
        obstacles = _obstacles(rng, int(rng.integers(*n)), half, radius, blend, rho)
        s = (-x, float(rng.uniform(-y, y)))
        g = (x, float(rng.uniform(-y, y)))
        a = _a(0, s, float(rng.uniform(-math.pi, math.pi)), g)
        a["goal"].append(float(rng.uniform(-math.pi, math.pi)))
        return [a], duration, [], obstacles, over
    return _feasible(seed, draw)


def field(seed: int) -> Drawn:
    """One robot of the default size (ϱ = 0.4 m) crossing 12 m through 4-10 obstacles
    of 0.3-0.9 m (blend 0.2-0.5 m) in the middle 8 m, from any start heading to a goal
    pose of any heading."""
    return _lone(7000 + seed, (4, 11), 4.0, (0.3, 0.9), (0.2, 0.5), 0.4, 6.0, 3.0, 200.0, {})


def field_fig5(seed: int) -> Drawn:
    """Fig. 5's scale (ϱ = 2 cm, k_u = 0.075): 6-10 obstacles of 2-4 cm over
    0.6 m × 0.6 m, start and goal poses on either side, any headings."""
    small = {"rho": 0.02, "d_m": 0.04, "d_r": 0.06, "d_c": 0.08, "R_c": 0.1,
             "epsilon": 0.005, "goal_radius": 0.002, "k_u": 0.075, "control_period": 0.01,
             "goal_tolerance": 0.01}
    return _lone(7500 + seed, (6, 11), 0.3, (0.02, 0.04), (0.01, 0.03), 0.02, 0.45, 0.3, 150.0,
                 small)


def field_crowd(seed: int) -> Drawn:
    """4-8 robots on a 6-7 m circle swapping sides through 3-6 obstacles of 0.3-0.8 m
    in the middle 6 m (goals to ± 0.3 m)."""
    def draw(rng):
        n = int(rng.integers(4, 9))
        radius = float(rng.uniform(6, 7))
        obstacles = _obstacles(rng, int(rng.integers(3, 7)), 3.0, (0.3, 0.8), (0.2, 0.4), 0.4)
        agents = []
        for k in range(n):
            a = 2 * math.pi * k / n + float(rng.normal(0, 0.05))
            j = rng.normal(0, 0.3, 2)
            agents.append(_a(k, (radius * math.cos(a), radius * math.sin(a)),
                             a + math.pi + float(rng.normal(0, 0.2)),
                             (-radius * math.cos(a) + j[0], -radius * math.sin(a) + j[1])))
        return agents, 200.0, [], obstacles, {}
    return _feasible(7800 + seed, draw)


FAMILIES: dict[str, Callable[[int], Drawn]] = {
    "field": field,
    "field-fig5": field_fig5,
    "field-crowd": field_crowd,
    "ring": ring,
    "circle-b": circle_b,
    "circle-b-turning": lambda s: circle_b(s, turning=True),
    "crowd": crowd,
    "crowd-turning": lambda s: crowd(s, turning=True),
    "crowd-fast-b": lambda s: crowd(s, speeds=(0.3, 0.5)),
    "crowd-many-b": lambda s: crowd(s, n_range=(16, 21), b_range=(6, 9), base=8000),
    "four-way": four_way,
    "swap": swap,
    "dense": dense,
    "tight": tight,
    "loiter": loiter,
    "four-way-kill": lambda s: four_way(s, kill=True),
    "crowd-kill": crowd_kill,
}


def run_one(job: tuple[str, int, str]) -> dict[str, Any]:
    from protocol.scenario import ScenarioError, parse_scenario
    from world.sim import simulate

    family, seed, channel = job
    drawn = FAMILIES[family](seed)
    out: dict[str, Any] = {"family": family, "seed": seed, "channel": channel}
    try:
        sc = parse_scenario(tomllib.loads(to_toml(f"{family}-{seed}", seed, drawn,
                                                  CHANNELS[channel])), f"{family}:{seed}")
    except ScenarioError as e:
        return {**out, "infeasible": str(e).splitlines()[0]}
    s = simulate(sc).summary
    killed = sorted(t for f in drawn[2] if f["kind"] == "kill" for t in f["targets"])
    return {**out, "A": s["agents"]["A"], "B": s["agents"]["B"], "collisions": s["collisions"],
            "violations": s["violations"], "converged": s["converged"],
            "min_distance": s["min_distance"], "collision_pairs": s["collision_pairs"],
            "violation_pairs": s["violation_pairs"], "killed": killed,
            "uncounted": s["uncounted"]["violation_pairs"],
            "short": sorted(k for k, v in s["per_agent"].items()
                            if v["final_distance_to_goal"] > sc.sim.goal_tolerance),
            # of them, those that had been home: pushed off (by a class-B passing at the
            # end of the run, say), not stuck on the way; with what was nearest at the end
            "pushed": [(r["id"], r["nearest"], r["nearest_distance"])
                       for r in s["not_converged"] if r["first_arrival"] is not None],
            # of all short, those whose goal a body stands nearer than d_m to at the end
            # (nobody can stand on it then without a violation), with that body and its
            # distance
            "taken": [(r["id"], r["goal_taken_by"], r["goal_taken_distance"])
                      for r in s["not_converged"] if r["goal_taken_by"] is not None]}


def main(argv: list[str]) -> int:
    if (len(argv) not in (3, 4) or any(f not in FAMILIES for f in argv[0].split(","))
            or (len(argv) == 4 and any(c not in CHANNELS for c in argv[3].split(",")))):
        print(__doc__.split("\n\n")[1], "\nfamilies:", ", ".join(FAMILIES), "\nchannels:",
              ", ".join(CHANNELS), file=sys.stderr)
        return 2
    channels = argv[3].split(",") if len(argv) == 4 else ["ideal"]
    first, count = int(argv[1]), int(argv[2])
    jobs = [(f, s, c) for c in channels for f in argv[0].split(",")
            for s in range(first, first + count)]
    return emit(run_one, jobs)


def emit(fn: Callable[[Any], dict[str, Any]], jobs: list) -> int:
    """Run ``fn`` over ``jobs`` on two worker processes; one JSON line per result, in
    the jobs' order, as each comes."""
    with ProcessPoolExecutor(2) as pool:
        for res in pool.map(fn, jobs):
            print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

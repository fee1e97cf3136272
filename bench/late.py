"""``python -m bench.late``: zfleet sim with late controls, to compare what a robot
does while its controls do not come (world.core.late_command) on the scan families.

    python -m bench.late F L VARIANTS FAMILIES FIRST_SEED COUNT

Each agent's controls are late in stalls: a two-state Markov chain per agent, a
fraction F of the periods late, stalls of L periods on average. A late period's
command is the world's: the plan the last on-time control carried, or its hold,
or the brake. The agent still decides in a late period (its memory moves on, its
state is broadcast with the command the robot really got), which is harsher than
the runtime's stalls, where the observations stall too. VARIANTS, comma-separated:
``plan`` (the default plan), ``half`` (a class-A neighbour's margin growing by half
its ubound, not all of it), ``hold`` (robust.plan_horizon = 0), ``hS`` (the plan
over S seconds, e.g. ``h3``: robust.plan_horizon = S). One JSON line per
run on standard output (docs/reliability.md §2 has what it measured).
"""

import random
import sys
import tomllib
import zlib
from dataclasses import replace
from typing import Any


def run(job: tuple[float, float, str, str, int]) -> dict[str, Any]:
    """One scan run with late controls; its figures."""
    import protocol.contingency as pc
    import world.sim as ws
    from bench import scan
    from protocol.scenario import ScenarioError, parse_scenario
    from world.core import hold_periods, late_command

    frac, mean, variant, family, seed = job
    text = scan.to_toml(f"{family}-{seed}", seed, scan.FAMILIES[family](seed), {})
    try:
        sc = parse_scenario(tomllib.loads(text), family)
    except ScenarioError:
        return {"family": family, "seed": seed, "infeasible": True}
    if variant == "hold":
        sc = replace(sc, robust=replace(sc.robust, plan_horizon=0.0))
    elif _horizon(variant):
        sc = replace(sc, robust=replace(sc.robust, plan_horizon=float(variant[1:])))
    share = 0.5 if variant == "half" else 1.0
    steps = pc.plan_steps(sc.robust.plan_horizon, sc.sim.control_period)
    hold = hold_periods(sc.sim.control_period)
    rng = random.Random(zlib.crc32(f"{family} {seed} {frac} {mean}".encode()))
    # stalls end with probability 1/L per period; a fraction F of periods late
    p_end = 1.0 / mean
    p_start = min(1.0, frac / (mean * (1.0 - frac)))
    state: dict[int, list] = {}  # per Memory: [next late, u, ω, plan, lag]
    orig = ws.decide

    def deciding(x, y, th, goal, nbrs, p, r, mem, obstacles, bump):
        d = orig(x, y, th, goal, nbrs, p, r, mem, obstacles, bump)
        s = state.get(id(mem))
        if s is None:
            s = state[id(mem)] = [False, d.u, d.omega, (), 0]
        late = s[0]
        s[0] = rng.random() >= p_end if late else rng.random() < p_start
        if late:
            s[4] += 1
            u, w, _how = late_command(s[1], s[2], s[3], s[4], hold)
            return d._replace(u=u, omega=w)
        s[1], s[2], s[4] = d.u, d.omega, 0
        # the plan is only ever played when the next period is late: computed only then
        s[3] = (pc.contingency(x, y, th, goal, nbrs, p, r, mem, d.u, d.omega, steps,
                               obstacles, bump, share=share) if s[0] and steps else ())
        return d

    ws.decide = deciding
    try:
        s = ws.simulate(sc).summary
    finally:
        ws.decide = orig
    return {"family": family, "seed": seed, "variant": variant, "F": frac, "L": mean,
            "viol": s["violations"], "coll": s["collisions"], "conv": s["converged"],
            "A": s["agents"]["A"], "AA": s["min_distance"]["AA"], "AB": s["min_distance"]["AB"],
            "pairs": s["violation_pairs"]}


def _horizon(v: str) -> bool:
    """Whether ``v`` is an ``hS`` variant with S a positive number of seconds."""
    try:
        return v.startswith("h") and float(v[1:]) > 0.0
    except ValueError:
        return False


def main(argv: list[str]) -> int:
    if len(argv) != 6:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    F, L = float(argv[0]), float(argv[1])
    if not (0.0 <= F < 1.0 and L >= 1.0):
        print("F must be in [0, 1) and L >= 1", file=sys.stderr)
        return 2
    variants, fams = argv[2].split(","), argv[3].split(",")
    from bench.scan import FAMILIES, emit

    bad = [v for v in variants if v not in ("plan", "half", "hold") and not _horizon(v)]
    bad += [f for f in fams if f not in FAMILIES]
    if bad:
        print(f"unknown variant or family: {', '.join(bad)}", file=sys.stderr)
        return 2
    first, count = int(argv[4]), int(argv[5])
    return emit(run, [(F, L, v, f, s) for f in fams for s in range(first, first + count)
                      for v in variants])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

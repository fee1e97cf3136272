"""Cost of one agent's decision: ``decide()`` and ``build_neighbours()`` per call.

Each neighbour count is timed over ``SETS`` independent random situations (one
warm ``Memory`` each), cycled in one loop so that the figure averages over the
branches of the speed law (bounds met, squeezes resolved by max-min, class-B
and class-A terms) instead of timing one lucky geometry.

The situations are built to exercise the whole path: every class-A neighbour
sits inside its safe-speed band (effective distance in [d_m, d_ε], with 50 ms
old information as in a simulation at control period 0.05 s), every class-B
neighbour inside [d_m, d_c], all of them within d_c so that they enter the
field (19) too, and the agent is well away from its goal and already in the
conflict (held u_iε).
"""

from __future__ import annotations

import collections
import gc
import itertools
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from bench.timing import time_calls
from protocol.contingency import contingency, plan_steps
from protocol.decision import (
    KERNELS,
    Goal,
    Heard,
    Memory,
    Neighbour,
    Sensed,
    build_neighbours,
    decide,
    kernel,
    set_kernel,
)
from protocol.fields import AgentBump
from protocol.params import Params, Robust

NAME = "decision"
COUNTS = (0, 2, 4, 8, 16)
TARGET_US = 20.0  # at 8 neighbours
TARGET_N = 8
SETS = 32
AGE = 0.05  # s, age of class-A information (one control period of the default scenarios)


def _situation(rng: np.random.Generator, n: int, params: Params):
    """One agent at the origin and ``n`` neighbours inside the conflict band."""
    theta, goal = _start(rng)
    n_b = n // 4
    u_max = params.u_max
    d_eps = params.d_eps
    nbrs = []
    for k in range(n):
        is_b = k >= n - n_b
        if is_b:
            d = float(rng.uniform(params.d_m + 0.02, params.d_c - 0.02))
        else:
            # effective distance d - u_max * age within [d_m, d_eps]
            d = float(rng.uniform(params.d_m + 0.01, d_eps - 0.005)) + u_max * AGE
        bearing = float(rng.uniform(-math.pi, math.pi))
        nbrs.append(_neighbour(rng, k, d * math.cos(bearing), d * math.sin(bearing), is_b,
                               params))
    return theta, goal, nbrs


def _start(rng: np.random.Generator) -> tuple[float, Goal]:
    """The agent's heading and a goal 4-8 m off at a random bearing."""
    theta = float(rng.uniform(-math.pi, math.pi))
    a = float(rng.uniform(-math.pi, math.pi))
    dist = float(rng.uniform(4.0, 8.0))
    gx, gy = dist * math.cos(a), dist * math.sin(a)
    return theta, Goal.make(gx, gy, math.atan2(gy, gx))


def _neighbour(rng: np.random.Generator, k: int, x: float, y: float, is_b: bool,
               params: Params) -> Neighbour:
    """A neighbour at (x, y): a class-B at 0.1-0.3 m/s sensed now, or a class-A at up to
    k_u heard AGE ago (b set with probability 0.2, nc 0.1), heading anywhere."""
    th = float(rng.uniform(-math.pi, math.pi))
    if is_b:
        speed = float(rng.uniform(0.1, 0.3))
        return Neighbour(f"b{k:02d}", x, y, th, speed, 0.0, True, False, False, speed)
    u = float(rng.uniform(0.0, params.k_u))
    b = bool(rng.random() < 0.2)
    nc = bool(rng.random() < 0.1)
    # infl as build_neighbours gives it (field mode: u_max × age)
    return Neighbour(f"a{k:02d}", x, y, th, u, AGE, False, b, nc, params.u_max,
                     params.u_max * AGE, busy=nc)


_CROWD_GAP = 0.02  # m beyond d_m between any two bodies of a crowd that can exist
_CROWD_TRIES = 50  # spots drawn in a band before the band moves out
_CROWD_STEP = 0.1  # m the band moves out by


def _crowd_situation(rng: np.random.Generator, n: int, params: Params):
    """One agent at the origin and ``n`` neighbours as near to it as bodies can stand:
    every two of them (the agent too) at least d_m + _CROWD_GAP apart.

    _situation puts every neighbour inside its band at once, and then most of them are
    nearer than d_m to each other (about seven bodies fit around an agent at d_m). Here
    the kinds come in a random order (a quarter class-B, as there), and each neighbour
    takes the first free spot of _CROWD_TRIES drawn in its band (class-B [d_m, d_c],
    class-A effective distance [d_m, d_ε]); where none is free the band moves out by
    _CROWD_STEP, and again, until one is. So the nearest neighbours are in their bands,
    class-B among them as often as class-A, and the rest stand as near as they can."""
    theta, goal = _start(rng)
    n_b = n // 4
    kinds = [True] * n_b + [False] * (n - n_b)
    rng.shuffle(kinds)
    u_max = params.u_max
    apart = params.d_m + _CROWD_GAP
    spots: list[tuple[float, float]] = [(0.0, 0.0)]
    nbrs = []
    for k, is_b in enumerate(kinds):
        # (class-A: effective distance d − u_max × age in [d_m + 1 cm, d_ε − 5 mm], as in
        # _situation)
        lo = params.d_m + _CROWD_GAP if is_b else params.d_m + 0.01 + u_max * AGE
        hi = params.d_c - 0.02 if is_b else params.d_eps - 0.005 + u_max * AGE
        spot = None
        while spot is None:
            for _ in range(_CROWD_TRIES):
                d = float(rng.uniform(lo, hi))
                bearing = float(rng.uniform(-math.pi, math.pi))
                p = (d * math.cos(bearing), d * math.sin(bearing))
                if all(math.dist(p, q) >= apart for q in spots):
                    spot = p
                    break
            lo, hi = hi, hi + _CROWD_STEP
        spots.append(spot)
        nbrs.append(_neighbour(rng, k, spot[0], spot[1], is_b, params))
    return theta, goal, nbrs


def _sensing(nbrs: list[Neighbour], now: float):
    """What the simulator hands ``build_neighbours`` for the same situation."""
    sensed = [Sensed(nb.id, nb.x, nb.y, nb.theta, nb.u, nb.is_b, now) for nb in nbrs]
    heard = {nb.id: Heard(now - AGE, nb.x, nb.y, nb.theta, nb.u, nb.b, nb.nc, nb.jam, nb.b_silent)
             for nb in nbrs if not nb.is_b}
    b_speed = {nb.id: nb.ubound for nb in nbrs if nb.is_b}
    return sensed, heard, b_speed


def _classify(theta, goal, nbrs, params, robust, bump):
    """Warm a Memory on this situation; return it, whether the bounds were squeezed, whether
    the law ended in a bounded case, and whether the guard replaced the command."""
    mem = Memory()
    for _ in range(3):  # warm: in the conflict, u_iε held, band state settled
        decide(0.0, 0.0, theta, goal, nbrs, params, robust, mem, (), bump)
    before = mem.n_dropped
    guarded = mem.n_guard
    dec = decide(0.0, 0.0, theta, goal, nbrs, params, robust, mem, (), bump)
    return mem, mem.n_dropped > before, dec.case >= 2, mem.n_guard > guarded


def measure(quick: bool = False) -> list[dict]:
    params = Params()
    robust = Robust()
    unguarded = Robust(guard_horizon=0.0)
    # the paper's rules and our cheap ones: without the guard and the planned escape
    paper = Robust(guard_horizon=0.0, escape_horizon=0.0)
    bump = AgentBump(params.d_r, params.d_c)
    repeat = 3 if quick else 7
    min_time = 0.05 if quick else 0.2
    now = 10.0
    rows = []
    for n in COUNTS:
        rng = np.random.default_rng(1000 + n)
        mix, met, sq, builds, mix_off, mix_paper = [], [], [], [], [], []
        n_sq = n_bounded = n_guard = 0
        tries = 0
        while (len(mix) < SETS or (n and len(met) < SETS) or (n and len(sq) < SETS)) \
                and tries < 20 * SETS:
            tries += 1
            theta, goal, nbrs = _situation(rng, n, params)
            mem, squeezed, bounded, guarded = _classify(theta, goal, nbrs, params, robust, bump)
            args = (0.0, 0.0, theta, goal, nbrs, params, robust, mem, (), bump)
            if len(mix) < SETS:
                mix.append(args)
                n_sq += squeezed
                n_bounded += bounded
                n_guard += guarded
                mem_off = _classify(theta, goal, nbrs, params, unguarded, bump)[0]
                mix_off.append((*args[:6], unguarded, mem_off, (), bump))
                mem_paper = _classify(theta, goal, nbrs, params, paper, bump)[0]
                mix_paper.append((*args[:6], paper, mem_paper, (), bump))
                sensed, heard, b_speed = _sensing(nbrs, now)
                bmem = Memory()
                bargs = (now, 0.0, 0.0, params, robust, heard, sensed, b_speed, "self", bmem)
                assert len(build_neighbours(*bargs)) == n
                builds.append(bargs)
            # separate copies, so that the groups do not share a Memory
            mem2 = _classify(theta, goal, nbrs, params, robust, bump)[0]
            args2 = (*args[:7], mem2, (), bump)
            if squeezed and len(sq) < SETS:
                sq.append(args2)
            elif not squeezed and len(met) < SETS:
                met.append(args2)

        def timed(calls, repeat=repeat, min_time=min_time):
            if not calls:
                return None

            def loop(calls=calls):
                for a in calls:
                    decide(*a)
            return time_calls(loop, inner=len(calls), repeat=repeat, min_time=min_time)

        def run_build(builds=builds):
            for a in builds:
                build_neighbours(*a)

        crowd_rng = np.random.default_rng(5000 + n)
        crowd = []
        n_crowd_b = 0
        for _ in range(SETS):
            theta, goal, nbrs = _crowd_situation(crowd_rng, n, params)
            mem = _classify(theta, goal, nbrs, params, robust, bump)[0]
            n_crowd_b += any(nb.is_b and math.hypot(nb.x, nb.y) < params.d_c for nb in nbrs)
            crowd.append((0.0, 0.0, theta, goal, nbrs, params, robust, mem, (), bump))

        td = timed(mix)
        # the same calls on the pure-Python reference of the compiled searches
        kern = kernel()
        set_kernel("python")
        try:
            tpy = timed(mix)
        finally:
            set_kernel(kern)
        tp = timed(mix_paper)
        tc = timed(crowd)
        toff = timed(mix_off)
        tm = timed(met) if n else None
        ts = timed(sq) if n else None
        tb = time_calls(run_build, inner=len(builds), repeat=repeat, min_time=min_time)
        rows.append({"n": n, "decide_us": td.median * 1e6, "decide_best_us": td.best * 1e6,
                     "met_us": tm.median * 1e6 if tm else None,
                     "squeezed_us": ts.median * 1e6 if ts else None,
                     "build_us": tb.median * 1e6, "unguarded_us": toff.median * 1e6,
                     "paper_us": tp.median * 1e6, "crowd_us": tc.median * 1e6,
                     "python_us": tpy.median * 1e6,
                     "crowd_b_near": n_crowd_b / SETS,
                     "bounded": n_bounded / len(mix), "squeezed": n_sq / len(mix),
                     "guarded": n_guard / len(mix),
                     "n_met": len(met), "n_squeezed": len(sq)})
        print(f"  decide n={n:2d}: {td.median * 1e6:6.2f} µs  build_neighbours "
              f"{tb.median * 1e6:6.2f} µs", file=sys.stderr)
    return rows


def _us(v):
    return "—" if v is None else f"{v:.2f}"


def _few(k: int, n: int) -> str:
    return f" ({k} found)" if n and 0 < k < SETS else ""


def section(rows: list[dict], quick: bool) -> str:
    lines = [
        "| neighbours | `decide()` µs/call, random mix (median) | best | bounds met | squeezed "
        "| squeezed share of the mix | the mix without the guard | … nor the planned escape "
        "| guard changed the command | a crowd that can exist | its class-B within d_c "
        "| `build_neighbours()` µs/call | build + decide | the random mix, pure Python |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n']} | {r['decide_us']:.2f} | {r['decide_best_us']:.2f} | "
            f"{_us(r['met_us'])}{_few(r['n_met'], r['n'])} | "
            f"{_us(r['squeezed_us'])}{_few(r['n_squeezed'], r['n'])} | "
            f"{r['squeezed'] * 100:.0f} % | {r['unguarded_us']:.2f} | {r['paper_us']:.2f} | "
            f"{r['guarded'] * 100:.0f} % | {r['crowd_us']:.2f} | "
            f"{r['crowd_b_near'] * 100:.0f} % | {r['build_us']:.2f} | "
            f"{r['decide_us'] + r['build_us']:.2f} | {r['python_us']:.2f} |")
    at = next(r for r in rows if r["n"] == TARGET_N)
    ok = at["decide_us"] <= TARGET_US
    least = min(r["bounded"] for r in rows if r["n"])
    bounded = ("every call of the random mixes with neighbours ends in a bounded case "
               "(23a)–(23d)" if least >= 1.0 else
               f"in each random mix with neighbours, at least {least * 100:.0f} % of the calls "
               "end in a bounded case (23a)–(23d)")
    verdict = "**met**" if ok else "**not met**"
    out = [
        f"Target: `decide()` ≤ {TARGET_US:g} µs at {TARGET_N} neighbours, on the stress mix "
        f"below — {verdict} "
        f"({at['decide_us']:.2f} µs on the random mix; {_us(at['met_us'])} µs where the bounds "
        f"can all be met, {_us(at['squeezed_us'])} µs where they are squeezed; "
        f"{at['unguarded_us']:.2f} µs with `robust.guard_horizon = 0`, "
        f"{at['paper_us']:.2f} µs with `escape_horizon = 0` as well; "
        f"{at['crowd_us']:.2f} µs on a crowd that can exist; "
        f"{at['python_us']:.2f} µs on the random mix with the searches in pure Python).",
        "",
        *lines,
        "",
        f"Median of {3 if quick else 7} repeats (timeit-style, loop count chosen so one repeat "
        f"runs ≥ {0.05 if quick else 0.2:g} s); \"best\" is the fastest repeat. Each row cycles "
        f"through {SETS} random situations, each with its own warm `Memory`; the \"random "
        "mix\" is the first situations drawn, \"bounds met\" and \"squeezed\" are "
        f"{SETS} situations of each kind drawn from the same generator, timed separately. "
        "Default `Params()`/`Robust()`, no obstacles, `AgentBump` passed as the simulator "
        "does. A quarter of the neighbours (rounded down) are class-B; class-A information is "
        "50 ms old, class-A neighbours have `b` set with probability 0.2 and `nc` 0.1. Every "
        "neighbour is inside its band, so every one of them contributes a bound to the speed "
        f"law and a term to the field ({bounded}). "
        "\"Squeezed\": the bounds could not all be met and `_max_min` ran (quadratic in the "
        "number of bounds); with neighbours on random bearings all around the agent this is "
        "most situations from 4 neighbours on. `build_neighbours()` is timed in world mode (a "
        "sensed body list plus the last message heard from each class-A neighbour), as "
        "`zfleet sim` and the agent process call it. Figures include the benchmark's own loop "
        "and call overhead (≈ 0.1 µs). "
        "\"The mix without the guard\": the same situations with `robust.guard_horizon = 0`. "
        "Every situation with a class-B has it within d_c and neighbours closing inside their "
        "bands, so the guard predicts the command in all of them and searches its grid in "
        "most; \"guard changed the command\" is the share where it replaced it. \"… nor the "
        "planned escape\": `escape_horizon = 0` too (a pincer is escaped along the "
        "opening-rate heading instead of a planned way out), which leaves the paper's rules "
        "and the cheap ones of ours.",
        "",
        "8 or 16 neighbours all inside [d_m, d_ε] is more than can stand there: at d_m = 0.8 m "
        "about seven bodies fit around an agent, so in the random mix most neighbours are "
        "nearer than d_m to each other. \"A crowd that can exist\" is the same count of "
        f"neighbours ({SETS} situations, a quarter class-B) with every two bodies at least "
        f"d_m + {_CROWD_GAP:g} m apart: in a random order of kinds each neighbour takes the "
        "first free spot drawn in its band, and where the band is full it moves out "
        f"{_CROWD_STEP:g} m at a time. \"Its class-B within d_c\" is the share of those "
        "situations with a class-B inside d_c, where the guard runs.",
        "",
        f"The figures are of the `{kernel()}` kernel (`protocol.decision.kernel()`): the "
        "guard, the planned escape, the squeeze's max-min, the field's neighbour terms, "
        "the guard's view of reversals and the speed law's pass over the neighbours "
        "compiled (`protocol/_fast.c`) or, with "
        "`ZFLEET_KERNEL=python`, their pure-Python reference; both give the same decisions "
        "bit for bit (tests/unit/test_fast.py). \"The random mix, pure Python\" is the "
        "first column's calls on the reference.",
    ]
    return "\n".join(out)


def in_sim_profile(quick: bool = False) -> dict:
    """What ``zfleet sim`` actually asks of ``decide()`` on the reference scenario:
    how many neighbours per call, and how often the speed law is bounded or squeezed.
    """
    import collections

    import world.sim as ws
    from bench.scenarios import reference

    counts: collections.Counter[int] = collections.Counter()
    squeezed = 0
    orig = ws.decide

    def counting(x, y, th, goal, nbrs, params, robust, memory, obstacles=(), bump=None):
        nonlocal squeezed
        before = memory.n_dropped
        dec = orig(x, y, th, goal, nbrs, params, robust, memory, obstacles, bump)
        counts[len(nbrs)] += 1
        squeezed += memory.n_dropped > before
        return dec

    sc = reference(duration=30.0 if quick else 150.0)
    ws.decide = counting
    try:
        res = ws.simulate(sc)
    finally:
        ws.decide = orig
    return {"scenario": sc, "counts": dict(counts), "squeezed": squeezed,
            "cases": res.summary["cases"], "total": sum(counts.values())}


def profile_section(prof: dict) -> str:
    sc = prof["scenario"]
    tot = prof["total"]
    counts = prof["counts"]
    cases = prof["cases"]
    bounded = sum(cases[c] for c in ("a", "b", "c", "d"))
    mean = sum(k * v for k, v in counts.items()) / tot
    head = "| neighbours | " + " | ".join(str(k) for k in sorted(counts)) + " |"
    sep = "|---|" + "---:|" * len(counts)
    row = "| share of calls | " + " | ".join(
        f"{counts[k] / tot * 100:.2f} %" for k in sorted(counts)) + " |"
    n_a = len(sc.class_a)
    return "\n".join([
        f"For scale, what the simulator actually asks of `decide()` on the reference scenario "
        f"of the next section ({n_a} agents, {sc.sim.duration:g} s, control period "
        f"{sc.sim.control_period * 1000:g} ms, {tot} calls):",
        "",
        head,
        sep,
        row,
        "",
        f"Mean {mean:.2f} neighbours per call, at most {max(counts)}. The speed law ended in a "
        f"bounded case (23a)–(23d) in {bounded} calls ({bounded / tot * 100:.2g} %), squeezed "
        f"in {prof['squeezed']}; the rest were free ({cases['free']}) or in a conflict with "
        f"every neighbour outside its band ({cases['conflict']}).",
    ])


# The replayed benchmark: decide() on calls the simulator really made. The bundled
# scenarios never give an agent more than six neighbours at R_c = 1.25 m (d_m = 0.8 m
# leaves no room for more), so the same fleets are also run with a longer sensing and
# radio range: more neighbours heard, most of them outside d_c, as a robot with a
# longer-range sensor would see them.
REPLAY_SCENARIOS = ("paper-20", "paper-20-classB")
REPLAY_RANGES = (1.25, 4.5)  # m, R_c
REPLAY_KEEP = 128  # calls kept per neighbour count and run (a seeded reservoir)


def record_calls(spec: str, r_c: float, keep: int = REPLAY_KEEP, seed: int = 0,
                 duration: float | None = None) -> dict[int, list[tuple]]:
    """Run bundled scenario ``spec`` with R_c = ``r_c`` and keep, per neighbour count,
    up to ``keep`` of its decide() calls as (arguments, the Decision the run got), the
    arguments with a copy of the agent's Memory as it was when the call was made (a
    reservoir sample, seeded)."""
    import copy
    import random

    import world.sim as ws
    from protocol.scenario import load_scenario

    sets = [f"params.R_c={r_c!r}"]
    if duration is not None:
        sets.append(f"sim.duration={duration!r}")
    sc = load_scenario(spec, sets)
    rng = random.Random(seed)
    seen: dict[int, int] = {}
    kept: dict[int, list[tuple]] = {}
    orig = ws.decide

    def recording(*args):
        n = len(args[4])
        c = seen.get(n, 0) + 1
        seen[n] = c
        pool = kept.setdefault(n, [])
        j = c - 1 if c <= keep else rng.randrange(c)
        if j >= keep:
            return orig(*args)
        snap = copy.deepcopy(args)  # before the call: decide() updates the Memory
        dec = orig(*args)
        if j == len(pool):
            pool.append((snap, dec))
        else:
            pool[j] = (snap, dec)
        return dec

    ws.decide = recording
    try:
        ws.simulate(sc)
    finally:
        ws.decide = orig
    return kept


def replayed(quick: bool = False) -> list[dict]:
    """µs per decide() call on calls recorded from runs, per scenario, R_c and
    neighbour count (COUNTS)."""
    repeat = 3 if quick else 5
    min_time = 0.05 if quick else 0.1
    rows = []
    for spec in REPLAY_SCENARIOS:
        for r_c in REPLAY_RANGES:
            kept = record_calls(spec, r_c, keep=32 if quick else REPLAY_KEEP,
                                duration=40.0 if quick else None)
            cells = {}
            for n in COUNTS:
                calls = [a for a, _dec in kept.get(n, ())]
                if not calls:
                    cells[n] = None
                    continue

                def loop(calls=calls):
                    for a in calls:
                        decide(*a)
                t = time_calls(loop, inner=len(calls), repeat=repeat, min_time=min_time)
                n_b = sum(any(nb.is_b for nb in a[4]) for a in calls)
                cells[n] = (t.median * 1e6, len(calls), n_b)
            rows.append({"scenario": spec, "R_c": r_c, "cells": cells,
                         "most": max(kept)})
            print(f"  replayed {spec} R_c={r_c:g}: " + "  ".join(
                f"{n}:{c[0]:.1f}" for n, c in cells.items() if c), file=sys.stderr)
    return rows


def replay_section(rows: list[dict], quick: bool) -> str:
    head = "| scenario | R_c (m) | most neighbours | " + " | ".join(
        f"{n} neighbours" for n in COUNTS) + " |"
    lines = [head, "|---|---:|---:|" + "---:|" * len(COUNTS)]
    for r in rows:
        cells = []
        for n in COUNTS:
            c = r["cells"][n]
            cells.append("—" if c is None else f"{c[0]:.2f} ({c[1]}, {c[2]} with class-B)")
        lines.append(f"| `{r['scenario']}` | {r['R_c']:g} | {r['most']} | " + " | ".join(cells)
                     + " |")
    at = [r["cells"][TARGET_N][0] for r in rows if r["cells"][TARGET_N] is not None]
    worst = max(at) if at else None
    verdict = ("no run gave that many neighbours" if worst is None else
               f"{worst:.2f} µs at worst, {'within' if worst <= TARGET_US else 'over'} "
               f"the {TARGET_US:g} µs target")
    keep = 32 if quick else REPLAY_KEEP
    return "\n".join([
        f"The same function on calls the simulator really made ({TARGET_N} neighbours: "
        f"{verdict}). Each bundled fleet is run whole with the R_c shown and, per neighbour "
        f"count, up to {keep} of its `decide()` calls are kept (a seeded reservoir sample), "
        "each with a copy of the agent's `Memory` as it was, then timed like the table above "
        f"(median of {3 if quick else 5} repeats). Cells: µs per call (calls kept, how many "
        "of them with a class-B among the neighbours). At the bundled R_c = 1.25 m no agent "
        "ever has eight neighbours; at 4.5 m most of them are outside d_c, which is what a "
        "longer-range sensor sees: the stress case above puts every one of them inside its "
        "band at once." + (" Quick mode: runs cut to 40 s." if quick else ""),
        "",
        *lines,
    ])


def plan_cost(quick: bool = False) -> dict:
    """µs per control period of the contingency plan the agent sends with its control
    while a class-B is in view (``robust.plan_horizon`` at a 50 ms period), on top of
    decide(): the stress mix per
    neighbour count, and calls replayed from paper-20-classB (R_c = 1.25 m, every
    neighbour count together)."""
    params, robust = Params(), Robust()
    bump = AgentBump(params.d_r, params.d_c)
    steps = plan_steps(robust.plan_horizon, 0.05)
    repeat = 3 if quick else 5
    min_time = 0.05 if quick else 0.1

    def cost(calls):
        def loop(calls=calls):
            for a in calls:
                d = decide(*a)
                contingency(*a[:8], d.u, d.omega, steps, a[8], a[9])
        return time_calls(loop, inner=len(calls), repeat=repeat, min_time=min_time).median * 1e6

    mix = {}
    for n in COUNTS:
        rng = np.random.default_rng(1000 + n)
        calls = []
        for _ in range(8 if quick else SETS):
            theta, goal, nbrs = _situation(rng, n, params)
            mem = _classify(theta, goal, nbrs, params, robust, bump)[0]
            calls.append((0.0, 0.0, theta, goal, nbrs, params, robust, mem, (), bump))
        mix[n] = cost(calls)
    kept = record_calls("paper-20-classB", 1.25, keep=32 if quick else REPLAY_KEEP,
                        duration=40.0 if quick else None)
    calls = [a for pool in kept.values() for a, _dec in pool]
    rep = cost(calls)
    print(f"  plan ({steps} periods): " + "  ".join(f"{n}:{v:.0f}" for n, v in mix.items())
          + f"  replayed {rep:.0f} µs", file=sys.stderr)
    return {"steps": steps, "mix": mix, "replayed": rep, "n_replayed": len(calls)}


def plan_section(pc: dict) -> str:
    head = "| | " + " | ".join(f"{n} neighbours" for n in COUNTS) + " |"
    return "\n".join([
        f"The contingency plan (`protocol.contingency`, {pc['steps']} periods: "
        "`robust.plan_horizon` = 1 s at 50 ms), computed with every control while a "
        "class-B is in view: µs per control period for `decide()` plus the plan, a budget "
        "per period rather than a per-call target. With a class-B among the neighbours "
        f"(the stress mix from 4 neighbours on) it is about {pc['steps']} `decide()` "
        "calls; without one (0 and 2 neighbours) no plan is made. On "
        f"{pc['n_replayed']} calls replayed from `paper-20-classB` (R_c = 1.25 m, all "
        f"neighbour counts, with and without class-B) it is {pc['replayed']:.0f} µs, "
        "against a 50 ms period.",
        "",
        head,
        "|---|" + "---:|" * len(COUNTS),
        "| stress mix, decide + plan (µs) | " + " | ".join(
            f"{pc['mix'][n]:.0f}" for n in COUNTS) + " |",
    ])


# Instruction counts: wall-clock figures on a shared machine scatter by a quarter between
# runs, and machines differ from session to session; callgrind's count of the same loop
# does neither (the same to a few instructions in 10 or 50 passes).
COUNT_PASSES = 20
_ROOT = Path(__file__).resolve().parent.parent


def counted_passes(passes: int) -> None:
    """The random mix at TARGET_N neighbours (the table's first column), five passes to
    warm, then ``passes`` more inside itertools.starmap, so that callgrind's
    --toggle-collect=starmap_next counts those alone."""
    params = Params()
    robust = Robust()
    bump = AgentBump(params.d_r, params.d_c)
    rng = np.random.default_rng(1000 + TARGET_N)
    mix = []
    for _ in range(SETS):
        theta, goal, nbrs = _situation(rng, TARGET_N, params)
        mem = _classify(theta, goal, nbrs, params, robust, bump)[0]
        mix.append((0.0, 0.0, theta, goal, nbrs, params, robust, mem, (), bump))
    gc.collect()
    gc.disable()

    def one_pass():
        for a in mix:
            decide(*a)

    for _ in range(5):
        one_pass()
    collections.deque(itertools.starmap(one_pass, [()] * passes), maxlen=0)


def instruction_counts() -> dict[str, float] | None:
    """Instructions per decide() call on the random mix at TARGET_N neighbours, per
    kernel built here, counted by valgrind's callgrind; None without valgrind."""
    vg = shutil.which("valgrind")
    if vg is None:
        return None
    out = {}
    for kern in KERNELS:
        if kern == "c" and kernel() != "c":
            continue  # not built here
        r = subprocess.run(
            [vg, "--tool=callgrind", "--callgrind-out-file=/dev/null",
             "--toggle-collect=starmap_next", sys.executable, "-m", "bench.decision",
             "count", str(COUNT_PASSES)],
            cwd=_ROOT, capture_output=True, text=True, timeout=1800,
            env={**os.environ, "PYTHONHASHSEED": "0", "ZFLEET_KERNEL": kern})
        m = re.search(r"Collected : (\d+)", r.stderr)
        if r.returncode or m is None:
            print(f"  callgrind ({kern}) failed: {r.stderr[-300:]}", file=sys.stderr)
            return None
        out[kern] = int(m.group(1)) / (COUNT_PASSES * SETS)
        print(f"  callgrind {kern}: {out[kern]:,.0f} instructions per call", file=sys.stderr)
    return out


def counts_paragraph(counts: dict[str, float] | None) -> str:
    if counts is None:
        return ("Instruction counts: not measured (no valgrind here; `apt install "
                "valgrind` adds them).")
    cells = "; ".join(f"`{k}` kernel {v / 1000:,.1f} k" for k, v in counts.items())
    ratio = (f" ({counts['python'] / counts['c']:.1f}× fewer on the compiled kernel)"
             if {"c", "python"} <= counts.keys() else "")
    return (f"Instructions per `decide()` call at {TARGET_N} neighbours, the random mix "
            f"(valgrind's callgrind, {COUNT_PASSES} passes of its {SETS} situations after "
            f"five warm ones, the garbage collector off): {cells}{ratio}. Unlike the "
            "times, these do not move with the machine's load, nor between machines of one "
            "architecture with the same Python build: the figure to compare across sessions.")


def run(quick: bool = False) -> str:
    rows = measure(quick)
    print("  instruction counts (callgrind) ...", file=sys.stderr)
    counts = instruction_counts()
    print("  neighbour profile of the reference scenario ...", file=sys.stderr)
    prof = in_sim_profile(quick)
    print("  decide() on calls recorded from runs ...", file=sys.stderr)
    rep = replayed(quick)
    print("  the contingency plan per period ...", file=sys.stderr)
    pc = plan_cost(quick)
    return (section(rows, quick) + "\n\n" + counts_paragraph(counts) + "\n\n"
            + replay_section(rep, quick) + "\n\n" + plan_section(pc) + "\n\n"
            + profile_section(prof))


if __name__ == "__main__":
    # python -m bench.decision count PASSES: the loop instruction_counts() runs under
    # callgrind (ZFLEET_KERNEL picks the kernel)
    from protocol.decision import kernel_from_env

    if sys.argv[1:2] != ["count"] or len(sys.argv) != 3:
        sys.exit("usage: python -m bench.decision count PASSES")
    kernel_from_env(os.environ)
    counted_passes(int(sys.argv[2]))

"""Wall time of ``world.sim.simulate``: the reference scenario, fleet sizes, and
the plain numpy baseline (``bench.numpy_baseline``) on the same scenario.

Every run happens in a fresh interpreter (``bench.worker``), one after the
other, so that peak RSS belongs to that run alone and runs do not compete for
the two cores.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

from bench.scenarios import REFERENCE

NAME = "sim"
TARGET_S = 3.0  # reference scenario
TARGET_RATIO = 2.0  # baseline wall / ours
SCALING = (20, 100, 500)
SCALING_SPEC = {"seed": 3, "duration": 20.0, "control_period": 0.05}
BASELINE_SPEC = {"seed": 3, "n": 30, "duration": 30.0, "control_period": 0.01}

_ROOT = Path(__file__).resolve().parent.parent


def _worker(spec: dict) -> dict:
    print(f"  {spec.get('impl', 'sim'):5s} n={spec['n']} n_b={spec.get('n_b', 0)} "
          f"{spec['duration']:g} s cp={spec['control_period']:g} x{spec.get('repeat', 1)} ...",
          file=sys.stderr, flush=True)
    proc = subprocess.run([sys.executable, "-m", "bench.worker", json.dumps(spec)],
                          cwd=_ROOT, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"bench.worker failed for {spec}:\n{proc.stderr}")
    res = json.loads(proc.stdout)
    res["wall"] = statistics.median(res["walls"])
    return res


def _runs(r: dict) -> str:
    k = len(r["walls"])
    return f"{k} run" + ("s" if k != 1 else "")


def _mib(kib: int) -> str:
    return f"{kib / 1024:.0f}"


def _dist(v: float | None) -> str:
    return "—" if v is None else f"{v:.3f}"


def agreement(n_sets: int = 200) -> dict:
    """Largest difference between ``decide`` and the baseline's ``decide_np`` on the
    random in-band situations of the decision benchmark, five calls each with a
    memory carried between calls; in every other situation the class-A information
    is 0.2 s old, so that the plane choice (Robust.plane_age) is exercised too. The
    guard fires in about a sixth of the calls (all situations are in-band). Every third
    situation is then run again with its class-A neighbours reversing at every call,
    for the guard's Robust.guard_reversals; ``reversals`` counts the calls of those
    whose control differs with the rule off. Every fourth is also run with the agent
    parked on its goal, for stepping aside (``step_aside``: the calls in which it did),
    and every fifth with ω_max = 2 rad/s, for turning at the limit (``turn_first``: the
    calls whose u it cut; with the default parameters it never acts). Every sixth is run
    three times more with a dead robot (a silent standing body) beside a goal 0.9 m off:
    0.5 m from the goal (``blocked``: the calls waiting at it); 0.83 m from it (inside
    homing's d_m + 5 cm) with the agent already jammed, by the jam clock or the stall
    clock (``home_dead``: the calls homing past it); homing past it already with the
    body beyond d_c; and, alone with it, a goal 0.3 m off on its ring, lined up with the
    body or 0.3 rad round (the ring's closing in and scaled tangent)."""
    from bench.decision import _situation
    from bench.numpy_baseline import MemNp, NbInfo, bump_coefficients, decide_np, make_goal
    from protocol import decision as dec
    from protocol.decision import Goal, Memory, Neighbour, decide
    from protocol.fields import AgentBump
    from protocol.params import Params, Robust

    p, rb = Params(), Robust()
    plain = Robust(guard_reversals=False)
    bump = AgentBump(p.d_r, p.d_c)
    coef = bump_coefficients(p.d_r, p.d_c)
    dcoef = np.polyder(coef)
    rng = np.random.default_rng(7)
    worst = {"du": 0.0, "domega": 0.0, "calls": 0}
    plane = guard = escape = reversals = step_aside = turn_first = blocked = home_dead = 0
    slow = Params(omega_max=2.0)

    def both(theta, goal, g, nbrs, nps, params, m1, m2):
        """One call of decide and of the baseline on the same input: decide's Decision."""
        d = decide(0.0, 0.0, theta, goal, nbrs, params, rb, m1, (), bump)
        u, w, _b, _nc, _jam, _bs = decide_np(np.zeros(2), theta, g, nps, params, rb, m2, coef,
                                             dcoef)
        worst["du"] = max(worst["du"], abs(d.u - u))
        worst["domega"] = max(worst["domega"], abs(d.omega - w))
        worst["calls"] += 1
        return d

    for k in range(n_sets):
        n = (0, 1, 2, 3, 4, 6, 8)[k % 7]
        theta, goal, nbrs = _situation(rng, n, p)
        if k % 2:
            nbrs = [nb if nb.is_b else nb._replace(age=0.2, infl=nb.ubound * 0.2)
                    for nb in nbrs]
        nps = [NbInfo(nb.id, np.array([nb.x, nb.y]), nb.theta, nb.u, nb.age, nb.is_b, nb.b,
                      nb.nc, nb.ubound, busy=nb.busy, jam=nb.jam, name=nb.id,
                      b_silent=nb.b_silent) for nb in nbrs]
        g = make_goal(goal.x, goal.y, goal.theta)
        m1, m2 = Memory(), MemNp()
        for _ in range(5):
            both(theta, goal, g, nbrs, nps, p, m1, m2)
        plane += m1.n_plane
        guard += m1.n_guard
        escape += m1.n_escape
        if k % 4 == 0:
            # the same situation with the agent parked on its goal: its stepping aside
            # for a busy (b) or jammed neighbour closing in, or its standing still
            pg, pg_np = Goal.make(0.0, 0.0, theta), make_goal(0.0, 0.0, theta)
            m1, m2 = Memory(), MemNp()
            m1.arrived = m2.arrived = True
            for _ in range(5):
                both(theta, pg, pg_np, nbrs, nps, p, m1, m2)
            step_aside += m1.n_yield
        if k % 5 == 0:
            # the same situation turning at 2 rad/s: where (26) saturates, u is cut
            m1, m2, m3 = Memory(), MemNp(), Memory()
            for _ in range(5):
                d = both(theta, goal, g, nbrs, nps, slow, m1, m2)
                # the rule off: no speed is too fast to turn at ω_max
                saved, dec._TURN_RADIUS = dec._TURN_RADIUS, math.inf
                try:
                    d3 = decide(0.0, 0.0, theta, goal, nbrs, slow, rb, m3, (), bump)
                finally:
                    dec._TURN_RADIUS = saved
                turn_first += d.u < d3.u
        if k % 6 == 0:
            # a dead robot beside a goal 0.9 m off: covering it (0.5 m), or just past it
            # (0.83 m) with the agent jammed in the conflict already
            a = float(rng.uniform(-math.pi, math.pi))
            gx, gy = 0.9 * math.cos(a), 0.9 * math.sin(a)
            dg, dg_np = Goal.make(gx, gy, a), make_goal(gx, gy, a)
            for gap in (0.5, 0.83):
                side = a + float(rng.choice([-1.0, 1.0])) * float(rng.uniform(1.2, 2.0))
                bx, by = gx + gap * math.cos(side), gy + gap * math.sin(side)
                dead = Neighbour("dead", bx, by, 0.3, 0.0, 0.0, True, False, False, 0.0,
                                 0.0, False, True)
                dead_np = NbInfo("dead", np.array([bx, by]), 0.3, 0.0, 0.0, True, False,
                                 False, 0.0, name="dead", silent=True)
                m1, m2 = Memory(), MemNp()
                if gap > 0.5:
                    # jammed by the jam clock, or by the stall clock alone (every other)
                    by_stall = bool(k % 12)
                    for m in (m1, m2):
                        m.in_conflict, m.u_eps, m.best = True, 0.3, 0.0
                        m.jam = 0.0 if by_stall else p.jam_time
                        m.stall, m.stall_best = (p.jam_time, 0.0) if by_stall else (0.0, np.inf)
                for _ in range(5):
                    both(theta, dg, dg_np, [*nbrs, dead], [*nps, dead_np], p, m1, m2)
                    home_dead += m1.home_dead
                blocked += m1.n_blocked
            # homing past it already, with the body beyond d_c but in view: it goes on
            far = Neighbour("dead", gx - 0.9 * math.cos(a), gy - 0.9 * math.sin(a) + 1.25,
                            0.3, 0.0, 0.0, True, False, False, 0.0, 0.0, False, True)
            far_np = NbInfo("dead", np.array([far.x, far.y]), 0.3, 0.0, 0.0, True, False,
                            False, 0.0, name="dead", silent=True)
            m1, m2 = Memory(), MemNp()
            m1.home_dead = m2.home_dead = True
            for _ in range(3):
                both(theta, dg, dg_np, [*nbrs, far], [*nps, far_np], p, m1, m2)
                home_dead += m1.home_dead
            # a goal 0.3 m off on a dead robot's ring (0.82 m from it), alone: the body
            # lined up beyond the goal, or 0.3 rad round it, so that the ring's closing in
            # and its scaled tangent are exercised (at 0.9 m neither is)
            rg, rg_np = Goal.make(0.3 * math.cos(a), 0.3 * math.sin(a), a), \
                make_goal(0.3 * math.cos(a), 0.3 * math.sin(a), a)
            for turn in (0.0, 0.3 * float(rng.choice([-1.0, 1.0]))):
                bx = rg.x + 0.82 * math.cos(a + turn)
                by = rg.y + 0.82 * math.sin(a + turn)
                ring = Neighbour("dead", bx, by, 0.3, 0.0, 0.0, True, False, False, 0.0,
                                 0.0, False, True)
                ring_np = NbInfo("dead", np.array([bx, by]), 0.3, 0.0, 0.0, True, False,
                                 False, 0.0, name="dead", silent=True)
                m1, m2 = Memory(), MemNp()
                for m in (m1, m2):
                    m.in_conflict, m.u_eps, m.best, m.jam = True, 0.3, 0.0, p.jam_time
                for _ in range(3):
                    both(theta, rg, rg_np, [ring], [ring_np], p, m1, m2)
                    home_dead += m1.home_dead
        if k % 3:
            continue
        # the same situation again, its class-A neighbours reversing at every call
        m1, m2, m3 = Memory(), MemNp(), Memory()
        for call in range(5):
            if call:
                nbrs = [nb if nb.is_b else nb._replace(u=-nb.u) for nb in nbrs]
                for nb in nps:
                    if not nb.is_b:
                        nb.u = -nb.u
            d = both(theta, goal, g, nbrs, nps, p, m1, m2)
            d3 = decide(0.0, 0.0, theta, goal, nbrs, p, plain, m3, (), bump)
            reversals += (d3.u, d3.omega) != (d.u, d.omega)
        plane += m1.n_plane
        guard += m1.n_guard
    return {**worst, "plane": plane, "guard": guard, "escape": escape, "reversals": reversals,
            "step_aside": step_aside, "turn_first": turn_first, "blocked": blocked,
            "home_dead": home_dead}


def divergence(horizon: float = 10.0) -> dict:
    """When whole runs of ``simulate`` and the baseline part, on the baseline scenario
    cut to ``horizon`` seconds, comparing poses every 50 ms: the last sample where
    they agree to 1e-12 m (rounding) and the first where they differ by 1 mm."""
    from bench.numpy_baseline import simulate_numpy
    from bench.scenarios import build
    from world.sim import simulate

    sc = build(dict(BASELINE_SPEC, duration=horizon))[0]
    traj = simulate(sc).world.recorder.finish()
    trace: list = []
    simulate_numpy(sc, trace)
    t_np = np.array([x[0] for x in trace])
    pos_np = np.array([x[1] for x in trace])
    idx = np.searchsorted(t_np, traj.t[1:] - 1e-9)
    err = np.abs(traj.poses[1:, :, :2] - pos_np[idx]).max(axis=(1, 2))
    t = traj.t[1:]

    def first(mask):
        k = np.nonzero(mask)[0]
        return int(k[0]) if k.size else None

    k_part = first(err > 1e-12)
    k_mm = first(err > 1e-3)
    return {"horizon": horizon,
            "agree_until": float(t[k_part - 1]) if k_part else (None if k_part == 0 else horizon),
            "agree_err": float(err[:k_part].max()) if k_part else float(err.max()),
            "mm_at": float(t[k_mm]) if k_mm is not None else None}


def measure(quick: bool = False) -> dict:
    rep_ref = 1 if quick else 3
    ref_spec = dict(REFERENCE, duration=30.0 if quick else REFERENCE["duration"],
                    repeat=rep_ref)
    ref = _worker(ref_spec)
    scaling = []
    for n in SCALING:
        spec = dict(SCALING_SPEC, n=n, repeat=(3 if n <= 100 else 1) if quick else
                    (5 if n <= 100 else 3))
        scaling.append(_worker(spec))
    base = []
    for n_b in (0, 4):
        spec = dict(BASELINE_SPEC, n_b=n_b, duration=10.0 if quick else 30.0)
        ours = _worker(dict(spec, impl="sim", repeat=1 if quick else 3))
        theirs = _worker(dict(spec, impl="numpy", repeat=1 if quick else 2))
        base.append((spec, ours, theirs))
    print("  decide vs decide_np agreement ...", file=sys.stderr)
    agree = agreement()
    print("  simulate vs baseline divergence ...", file=sys.stderr)
    return {"ref": ref, "scaling": scaling, "baseline": base, "agreement": agree,
            "divergence": divergence()}


def section(m: dict, quick: bool) -> str:
    ref = m["ref"]
    ok = ref["wall"] <= TARGET_S
    lines = []
    if quick:
        lines += [f"*Quick run: reference scenario shortened to {ref['duration']:g} s; the "
                  f"{TARGET_S:g} s target applies to the full 150 s.*", ""]
    lines += [
        "### Reference scenario",
        "",
        f"`random_crossing({REFERENCE['seed']}, n={ref['n_a']}, "
        f"duration={ref['duration']:g}, control_period={ref['control_period']:g})`, "
        f"dt = 10 ms, perfect channel. Target: ≤ {TARGET_S:g} s — "
        + ((("**met**" if ok else "**not met**") + f" ({ref['wall']:.2f} s).") if not quick
           else "not checked by a quick run."),
        "",
        "| agents | simulated | control period | wall, median of "
        f"{len(ref['walls'])} (best) | agent-steps | agent-steps/s | µs per agent-step | "
        "peak RSS MiB | min A–A distance m | converged |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        f"| {ref['n_a']} | {ref['duration']:g} s | {ref['control_period'] * 1000:g} ms | "
        f"{ref['wall']:.2f} s ({min(ref['walls']):.2f} s) | {ref['control_steps']} | "
        f"{ref['control_steps'] / ref['wall']:,.0f} | "
        f"{ref['wall'] / ref['control_steps'] * 1e6:.1f} | {_mib(ref['rss_peak_kib'])} | "
        f"{_dist(ref['min_distance']['AA'])} | "
        f"{ref['converged']}/{ref['n_a']} |",
        "",
        "### Fleet size",
        "",
        f"`random_crossing(seed={SCALING_SPEC['seed']}, n=N, duration="
        f"{SCALING_SPEC['duration']:g}, control_period={SCALING_SPEC['control_period']:g})` "
        "(the square grows with √N, so the density is the same for every N). An agent-step is "
        "one `decide()` call, with the sensing, `build_neighbours`, message and kinematics "
        "work around it.",
        "",
        "| agents | generator (s to build) | wall, median (best) | agent-steps | agent-steps/s | "
        "µs per agent-step | RSS before sim MiB | peak RSS after sim MiB | min A–A distance m | "
        "converged in 20 s |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in m["scaling"]:
        lines.append(
            f"| {r['n_a']} | `{r['generator']}` ({r['gen_s']:.2f}) | {r['wall']:.2f} s "
            f"({min(r['walls']):.2f} s, {_runs(r)}) | {r['control_steps']} | "
            f"{r['control_steps'] / r['wall']:,.0f} | "
            f"{r['wall'] / r['control_steps'] * 1e6:.1f} | {_mib(r['rss_before_kib'])} | "
            f"{_mib(r['rss_peak_kib'])} | {_dist(r['min_distance']['AA'])} | "
            f"{r['converged']}/{r['n_a']} |")
    lines += [
        "",
        "Peak RSS is `resource.getrusage(RUSAGE_SELF).ru_maxrss` of a fresh process that built "
        "the scenario and ran the simulation (all repeats); \"before\" is the same after the "
        "imports and the scenario build, so the difference is what the simulation itself adds "
        "(trajectory and safety record included). Agent-steps/s and µs per agent-step use the "
        "median wall; they include the per-dt work (kinematics, safety sweep, recorder) that "
        "does not grow with the number of decisions, which is why small fleets at a 50 ms "
        "control period (5 integration steps per decision round) pay more per agent-step.",
        "",
        "### Against a plain numpy implementation",
        "",
        "`bench/numpy_baseline.py` (a baseline only, not used by the product) is the same "
        "simulator as a typical numpy user would write it: a per-agent loop over "
        "`np.array` 2-vectors with `np.linalg.norm`, `np.dot` and `np.arctan2` per "
        "neighbour, and all-pairs distances of the fleet with numpy at every dt. It does the "
        "same math as `decide()` + `field_and_rate()` (speed law as bounds with the max-min "
        "compromise, field with class-B and busy nodes weighted by k_b, homing, swirl, "
        "stepping aside, pincer escape, plane choice, analytic φ̇) and the same knowledge "
        "model (sensing within R_c, one-period-old messages, stale rules); "
        "`tests/unit/test_baseline.py` holds its controls to `decide()`'s. It does less "
        "than `zfleet sim` around it: no trajectory recorder, link model, message heap or "
        "age statistics. Acceptance: ours at least "
        f"{TARGET_RATIO:g}× faster.",
        "",
        "| scenario | `simulate()` wall | numpy baseline wall | ratio | min A–A m (ours / "
        "baseline) | min A–B m (ours / baseline) | converged (ours / baseline) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    ratios = []
    for spec, ours, theirs in m["baseline"]:
        ratio = theirs["wall"] / ours["wall"]
        ratios.append(ratio)
        name = (f"`random_crossing({spec['seed']}, n={spec['n']}, n_b={spec['n_b']}, "
                f"duration={spec['duration']:g}, control_period={spec['control_period']:g})`")
        lines.append(
            f"| {name} | {ours['wall']:.2f} s | {theirs['wall']:.2f} s | **{ratio:.1f}×** | "
            f"{_dist(ours['min_distance']['AA'])} / {_dist(theirs['min_distance']['AA'])} | "
            f"{_dist(ours['min_distance']['AB'])} / {_dist(theirs['min_distance']['AB'])} | "
            f"{ours['converged']} / {theirs['converged']} of {ours['n_a']} |")
    ag = m["agreement"]
    verdict = "**met**" if min(ratios) >= TARGET_RATIO else "**not met**"
    lines += [
        "",
        f"Ratio target (≥ {TARGET_RATIO:g}×): {verdict} (smallest ratio {min(ratios):.1f}×). "
        f"Walls are medians of {_runs(m['baseline'][0][1])} (ours) and "
        f"{_runs(m['baseline'][0][2])} (baseline), each in a fresh process.",
        "",
        f"Same math: on {ag['calls']} `decide()` calls over random in-band situations "
        "(0–8 neighbours, memory carried over five calls each; half of them with 0.2 s old "
        f"information, {ag['plane']} calls steered by the plane choice, {ag['guard']} commands "
        f"replaced by the guard; every third situation run again with its class-A neighbours "
        f"reversing at every call, {ag['reversals']} controls changed by the guard's reversal "
        "rule; every fourth run again parked on its goal, "
        f"{ag.get('step_aside', 0)} calls stepping aside; every fifth run again turning at "
        f"2 rad/s, {ag.get('turn_first', 0)} speeds cut while turning at the limit; every "
        "sixth again beside a dead robot, covering the goal, just past it, and with the "
        f"goal on its d_m ring: {ag.get('blocked', 0)} calls waiting, "
        f"{ag.get('home_dead', 0)} homing past it) the baseline's "
        f"controls agree with `decide()` to {max(ag['du'], 1e-300):.1e} m/s in u and "
        f"{max(ag['domega'], 1e-300):.1e} rad/s in ω. {_divergence_text(m['divergence'])}",
    ]
    return "\n".join(lines)


def _divergence_text(dv: dict) -> str:
    until = dv["agree_until"]
    if until is None:
        return "Whole runs differ from the first pose sample on."
    text = (f"Whole runs of the first scenario agree to {dv['agree_err']:.0e} m in every "
            f"pose (sampled every 50 ms) up to t = {until:.2f} s")
    if dv["mm_at"] is None:
        return text + f" and stay within 1 mm over the {dv['horizon']:g} s compared."
    return text + (f"; by t = {dv['mm_at']:.2f} s they differ by more than 1 mm. Close "
                   "encounters amplify rounding differences (`np.linalg.norm` vs `math.sqrt`, "
                   "wrapping by `arctan2(sin, cos)` vs `fmod`) by orders of magnitude per "
                   "control period (where an agent's field F* nearly cancels against a "
                   "neighbour's repulsion, φ is ill-conditioned and the heading law swings "
                   "between ±ω_max), so the two runs then follow different, equally valid "
                   "trajectories: compare minimum distances and convergence as statistics, "
                   "not digits.")


def run(quick: bool = False) -> str:
    return section(measure(quick), quick)


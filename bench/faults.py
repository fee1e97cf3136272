"""``python -m bench.faults``: the fault-injection sweep, into docs/reliability.md.

Runs ``zfleet sim`` (``world.sim.simulate``) over a grid of impaired channels
and process faults, several link seeds per cell, and rewrites only the text
between ``<!-- faults:sweep -->`` and ``<!-- /faults:sweep -->`` in
docs/reliability.md (everything else in that file is written by hand and kept),
plus one heat-map per metric in docs/img/.

Cells (every scenario gets all of them):

- the channel grid: delay ∈ {0, 0.1, 0.2, 0.3} s with jitter = delay/3, times
  Bernoulli loss ∈ {0, 0.1, 0.3, 0.5};
- Gilbert–Elliott bursts (the parameter sets A mild, B moderate, C harsh, D fade
  of the reference notes §2.2) at 0.1 s delay, and the worst channel of the
  stale-information tests (0.3 s, 0.1 s jitter, 50 % loss plus bursts);
- process faults on one agent during an encounter: kill, pause for 5 s and
  partition for 5 s (a live robot cut off from the radio), on the ideal channel
  and on 0.2 s / 30 % loss. The agent and the time come from the fault-free run
  of the same scenario: the class-A agent that spends longest with a neighbour
  within d_c, at the first time (≥ 1 s) its nearest neighbour comes within d_c.

Per cell, over its runs: the smallest A–A and A–B distance, collisions and
violations (distinct pairs, and in how many runs), arrivals (% of the class-A
agents that can arrive — a killed agent cannot — within goal_tolerance at the
end), and the age of information at use (p99, worst run).

``sim.seed`` only drives the link model, so on a bundled scenario a cell with a
deterministic channel (no loss, no jitter, no burst) is run once, not once per
seed. The random crowd (150 s of ``tests/support/gen.random_crossing(seed, n=12,
n_b=4)``: 12 class-A agents crossing a square, 4 class-B driving through it) is
a different crowd for every seed.

Options: ``--quick`` (2 seeds, no random crowd: about a minute), ``--seeds N``,
``--scenarios a,b``, ``--random/--no-random``, ``--workers`` (default 2),
``--no-write`` (print the section), ``--json PATH`` (every run's figures).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import re
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# Imported here, in the parent, so that every forked worker runs the same code
# even if the files change on disk while the sweep runs.
from protocol.params import Params
from protocol.scenario import ScenarioError, apply_overrides, load_scenario, parse_scenario
from world.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "reliability.md"
IMG = ROOT / "docs" / "img"

START = "<!-- faults:sweep -->"
END = "<!-- /faults:sweep -->"

BUNDLED = ("circle", "crossing", "paper-20-classB")
RANDOM = "random-12A4B"  # tests/support/gen.random_crossing(seed, n=12, n_b=4)
RANDOM_DURATION = 150.0  # s, as in the check of docs/protocol.md §8
DELAYS = (0.0, 0.1, 0.2, 0.3)  # s; jitter = delay / 3
LOSSES = (0.0, 0.1, 0.3, 0.5)
# Gilbert–Elliott (p_good_bad, p_bad_good, loss_bad, loss_good): notes §2.2, sets A–D.
GE_SETS = {
    "mild": (0.01, 0.3, 0.7, 0.001),
    "moderate": (0.02, 0.3, 1.0, 0.0),
    "harsh": (0.05, 0.2, 0.9, 0.01),
    "fade": (0.005, 0.05, 1.0, 0.0),
}
GE_DELAY = 0.1  # s, the delay the burst cells run at
FAULT_CHANNELS = {"ideal": (0.0, 0.0), "0.2 s/30 %": (0.2, 0.3)}
FAULT_KINDS = {"kill": None, "pause": 5.0, "partition": 5.0}  # kind → duration (s)

HEADLINE_DELAY = 0.2  # the acceptance-style line: no violation up to this delay ...
HEADLINE_LOSS = 0.3  # ... with this loss


# --------------------------------------------------------------------------- cells


@dataclass(frozen=True)
class Cell:
    """One column of the sweep: a channel, and optionally a fault on one agent."""

    key: str  # unique, stable (used in tables and JSON)
    label: str  # for tables
    group: str  # "grid", "burst" or "fault"
    channel: tuple[str, ...]  # --set overrides of [channel]
    delay: float = 0.0
    loss: float = 0.0
    fault: str | None = None  # kill | pause | partition
    duration: float | None = None  # s, pause / partition
    # the link model draws no random numbers (no jitter, loss or burst): the seed is irrelevant
    deterministic: bool = False


def _channel(delay: float, loss: float, burst: tuple[float, ...] | None = None,
             jitter: float | None = None) -> tuple[str, ...]:
    j = delay / 3.0 if jitter is None else jitter
    out = [f"channel.delay={delay!r}", f"channel.jitter={round(j, 6)!r}",
           f"channel.loss={loss!r}"]
    if burst is not None:
        g, b, lb, lg = burst
        out.append(f"channel.burst={{p_good_bad={g!r},p_bad_good={b!r},loss_bad={lb!r},"
                   f"loss_good={lg!r}}}")
    return tuple(out)


def grid_cell(delay: float, loss: float) -> Cell:
    return Cell(f"d{delay:g}-l{loss:g}", f"{delay:g} s / {100 * loss:.0f} %", "grid",
                _channel(delay, loss), delay, loss, deterministic=delay == 0 and loss == 0)


def default_cells() -> list[Cell]:
    cells = [grid_cell(d, q) for d in DELAYS for q in LOSSES]
    for name, ge in GE_SETS.items():
        p_gb, p_bg, l_bad, l_good = ge
        pi_b = p_gb / (p_gb + p_bg)
        mean = pi_b * l_bad + (1 - pi_b) * l_good
        cells.append(Cell(f"ge-{name}", f"GE {name} ({100 * mean:.1f} % mean, {1 / p_bg:.1f}-msg "
                          f"bursts) at {GE_DELAY:g} s", "burst", _channel(GE_DELAY, 0.0, ge),
                          GE_DELAY, mean))
    cells.append(Cell("worst", "0.3 s / 0.1 s jitter / 50 % + GE (0.05, 0.3, 0.9)", "burst",
                      _channel(0.3, 0.5, (0.05, 0.3, 0.9, 0.0), jitter=0.1), 0.3, 0.5))
    for ch_name, (d, q) in FAULT_CHANNELS.items():
        for kind, dur in FAULT_KINDS.items():
            what = kind if dur is None else f"{kind} {dur:g} s"
            key = f"{kind}-{'ideal' if d == 0 and q == 0 else f'd{d:g}-l{q:g}'}"
            cells.append(Cell(key, f"{what}, {ch_name}", "fault", _channel(d, q), d, q,
                              kind, dur, deterministic=d == 0 and q == 0))
    return cells


def quick_cells() -> list[Cell]:
    return default_cells()


# --------------------------------------------------------------------------- one run


def build_scenario(scenario: str, instance: int, overrides: Sequence[str]) -> Any:
    """A bundled scenario by name, or the random crowd number ``instance``."""
    if scenario == RANDOM:
        from tests.support.gen import random_crossing

        base = random_crossing(instance, n=12, n_b=4, duration=RANDOM_DURATION)
        return parse_scenario(apply_overrides(base.to_dict(), overrides), base.source)
    return load_scenario(scenario, overrides)


def pick_fault(world: Any, d_c: float, min_t: float = 1.0) -> tuple[str, float] | None:
    """The class-A agent that spends longest in conflict (nearest body within
    d_c) in a run, and the first time (≥ ``min_t``) it enters one."""
    traj = world.recorder.finish()
    poses = np.asarray(traj.poses)[:, :, :2]
    t = np.asarray(traj.t)
    if len(t) < 2 or poses.shape[1] < 2:
        return None
    diff = poses[:, :, None, :] - poses[:, None, :, :]
    d = np.sqrt((diff ** 2).sum(-1))
    n = d.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    nn = d.min(axis=2)  # (T, N)
    best: tuple[float, float, str] | None = None
    dt = float(t[1] - t[0])
    for k, (aid, cls) in enumerate(zip(traj.ids, traj.classes, strict=True)):
        if cls != "A":
            continue
        inside = (nn[:, k] <= d_c) & (t >= min_t)
        if not inside.any():
            continue
        first = float(t[int(np.argmax(inside))])
        score = float(inside.sum()) * dt
        if best is None or score > best[0]:
            best = (score, first, aid)
    if best is None:
        return None
    return best[2], round(best[1], 2)


def fault_override(kind: str, target: str, at: float, duration: float | None) -> str:
    dur = "" if duration is None else f", duration = {duration!r}"
    return f'faults=[{{at = {at!r}, kind = "{kind}", targets = ["{target}"]{dur}}}]'


@dataclass(frozen=True)
class Job:
    scenario: str
    instance: int  # random crowd number (bundled: 0)
    seed: int  # sim.seed (the link model's randomness)
    cell: str
    overrides: tuple[str, ...]
    killed: str | None = None
    want_pick: bool = False


def run_job(job: Job) -> dict[str, Any]:
    """Simulate one (scenario, seed, cell); returns plain, picklable figures."""
    sc = build_scenario(job.scenario, job.instance, job.overrides)
    t0 = time.perf_counter()
    res = simulate(sc)
    s = res.summary
    tol = sc.sim.goal_tolerance
    can_arrive = [k for k in s["per_agent"] if k != job.killed]
    arrived = sum(1 for k in can_arrive if s["per_agent"][k]["final_distance_to_goal"] <= tol)
    out = {
        "scenario": job.scenario, "instance": job.instance, "seed": job.seed, "cell": job.cell,
        "aa": s["min_distance"]["AA"], "ab": s["min_distance"]["AB"],
        "collisions": s["collisions"], "violations": s["violations"],
        "arrived": arrived, "can_arrive": len(can_arrive),
        "age_p99": s["messages"]["age_p99"], "stalled": len(s.get("stalled", [])),
        "violation_pairs": s.get("violation_pairs", []),
        # a class-B (which avoids no one) driving into the robot we killed or paused,
        # after the fault: a B–B pair, which summary.json keeps out of its counts
        # (world.safety) and lists under "uncounted"
        "dead_b": s["uncounted"]["violations"],
        "collision_pairs": s.get("collision_pairs", []),
        "dead_b_collisions": s["uncounted"]["collisions"],
        "uncounted_pairs": s["uncounted"]["violation_pairs"],
        "first_violation": s.get("first_violation"),
        "faults": [f["kind"] for f in s.get("faults", [])],
        "wall": time.perf_counter() - t0,
    }
    if job.want_pick:
        out["pick"] = pick_fault(res.world, sc.params.d_c)
    return out


# --------------------------------------------------------------------------- the sweep


@dataclass
class Sweep:
    scenarios: list[str]
    cells: list[Cell]
    seeds: list[int]
    runs: list[dict[str, Any]] = field(default_factory=list)
    picks: dict[tuple[str, int], tuple[str, float] | None] = field(default_factory=dict)
    wall: float = 0.0
    duration: float | None = None  # s, sim.duration override (None: the scenario's)

    def cell_runs(self, scenario: str, cell: str) -> list[dict[str, Any]]:
        return [r for r in self.runs if r["scenario"] == scenario and r["cell"] == cell]


def _map(fn: Callable[[Job], dict[str, Any]], jobs: list[Job], workers: int,
         progress: Callable[[int, int], None] | None) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    if workers <= 1 or len(jobs) <= 1:
        for k, j in enumerate(jobs):
            out.append(fn(j))
            if progress:
                progress(k + 1, len(jobs))
        return out
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    with ctx.Pool(workers) as pool:
        for k, r in enumerate(pool.imap_unordered(fn, jobs, chunksize=1)):
            out.append(r)
            if progress:
                progress(k + 1, len(jobs))
    return out


def _cost(scenario: str) -> int:
    return {"paper-20-classB": 3, RANDOM: 2}.get(scenario, 1)


def run_sweep(scenarios: Sequence[str], cells: Sequence[Cell], seeds: Sequence[int], *,
              workers: int = 2, duration: float | None = None,
              progress: Callable[[str], None] | None = None) -> Sweep:
    """Every scenario × cell × seed (deterministic bundled cells once)."""
    t0 = time.perf_counter()
    if RANDOM in scenarios:
        import tests.support.gen  # noqa: F401  (in the parent, before forking)
    sw = Sweep(list(scenarios), list(cells), list(seeds), duration=duration)
    extra = () if duration is None else (f"sim.duration={duration!r}",)
    ideal = grid_cell(0.0, 0.0)

    def instances(scen: str) -> list[tuple[int, int]]:  # (instance, sim.seed)
        if scen == RANDOM:
            return [(s, s) for s in random_instances(len(seeds), start=min(seeds))]
        return [(0, s) for s in seeds]

    def say(phase: str) -> Callable[[int, int], None]:
        def cb(k: int, n: int) -> None:
            if progress and (k == n or k % max(1, n // 10) == 0):
                progress(f"{phase}: {k}/{n} runs, {time.perf_counter() - t0:.0f} s")
        return cb

    # Phase 1: the fault-free, ideal run of every scenario instance. It is also
    # the ideal cell, and it says whom to fault and when.
    ref_jobs = []
    for scen in scenarios:
        # a bundled scenario's ideal run does not depend on the seed
        for inst, seed in (instances(scen) if scen == RANDOM else instances(scen)[:1]):
            ref_jobs.append(Job(scen, inst, seed, ideal.key,
                                (*ideal.channel, f"sim.seed={seed}", *extra), want_pick=True))
    ref_jobs.sort(key=lambda j: -_cost(j.scenario))
    refs = _map(run_job, ref_jobs, workers, say("reference runs"))
    for r in refs:
        sw.picks[(r["scenario"], r["instance"])] = r.pop("pick")
    if any(c.key == ideal.key for c in cells):
        sw.runs.extend(refs)

    jobs = []
    for scen in scenarios:
        for inst, seed in instances(scen):
            for c in cells:
                if c.key == ideal.key:
                    continue
                if scen != RANDOM and c.deterministic and seed != seeds[0]:
                    continue  # the seed changes nothing here
                ov = [*c.channel, f"sim.seed={seed}", *extra]
                killed = None
                if c.fault is not None:
                    pick = sw.picks.get((scen, inst))
                    if pick is None:
                        continue
                    target, at = pick
                    ov.append(fault_override(c.fault, target, at, c.duration))
                    killed = target if c.fault == "kill" else None
                jobs.append(Job(scen, inst, seed, c.key, tuple(ov), killed))
    jobs.sort(key=lambda j: -_cost(j.scenario))
    sw.runs.extend(_map(run_job, jobs, workers, say("sweep")))
    sw.wall = time.perf_counter() - t0
    return sw


def random_instances(n: int, start: int = 0) -> list[int]:
    """The first ``n`` seeds ≥ ``start`` whose random crowd is a valid scenario."""
    from tests.support.gen import random_crossing

    out: list[int] = []
    s = start
    while len(out) < n and s < start + 10 * n + 10:
        try:
            random_crossing(s, n=12, n_b=4, duration=1.0)
            out.append(s)
        except (ScenarioError, RuntimeError):
            pass
        s += 1
    return out


# --------------------------------------------------------------------------- figures


@dataclass
class CellStats:
    runs: int
    aa: float | None
    ab: float | None
    collisions: int
    coll_runs: int
    violations: int
    viol_runs: int
    arrived_mean: float  # %
    arrived_min: float  # %
    age_p99: float  # s, worst run
    stalled: int
    dead_b: int = 0  # uncounted pairs within d_m: a class-B and the stopped robot
    dead_b_coll: int = 0  # ... and touching

    @property
    def min_d(self) -> float | None:
        vals = [v for v in (self.aa, self.ab) if v is not None]
        return min(vals) if vals else None


def _min(vals: Iterable[float | None]) -> float | None:
    v = [x for x in vals if x is not None and math.isfinite(x)]
    return min(v) if v else None


def stats(runs: Sequence[dict[str, Any]]) -> CellStats | None:
    if not runs:
        return None
    pct = [100.0 * r["arrived"] / r["can_arrive"] if r["can_arrive"] else 100.0 for r in runs]
    return CellStats(
        runs=len(runs), aa=_min(r["aa"] for r in runs), ab=_min(r["ab"] for r in runs),
        collisions=sum(r["collisions"] for r in runs),
        coll_runs=sum(1 for r in runs if r["collisions"]),
        violations=sum(r["violations"] for r in runs),
        viol_runs=sum(1 for r in runs if r["violations"]),
        arrived_mean=float(np.mean(pct)), arrived_min=float(min(pct)),
        age_p99=max(r["age_p99"] or 0.0 for r in runs),
        stalled=sum(r["stalled"] for r in runs), dead_b=sum(r.get("dead_b", 0) for r in runs),
        dead_b_coll=sum(r.get("dead_b_collisions") or 0 for r in runs))


def _f(v: float | None, nd: int = 3) -> str:
    return "—" if v is None else f"{v:.{nd}f}"


def _count(n: int, runs_with: int, runs: int, dead_b: int = 0) -> str:
    note = f" (+{dead_b} not counted: a class-B into the stopped robot)" if dead_b else ""
    if n == 0:
        return f"0{note}"
    return f"**{n}** in {runs_with}/{runs}{note}"


def table(sw: Sweep, scenario: str, d_m: float) -> str:
    rows = ["| cell | runs | min d A–A (m) | min d A–B (m) | collisions | violations "
            "| arrived % mean (worst) | AoI p99 (s) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for c in sw.cells:
        st = stats(sw.cell_runs(scenario, c.key))
        if st is None:
            continue

        def dist(v: float | None) -> str:
            s = _f(v)
            return f"**{s}**" if v is not None and v < d_m else s

        rows.append(f"| {c.label} | {st.runs} | {dist(st.aa)} | {dist(st.ab)} "
                    f"| {_count(st.collisions, st.coll_runs, st.runs, st.dead_b_coll)} "
                    f"| {_count(st.violations, st.viol_runs, st.runs, st.dead_b)} "
                    f"| {st.arrived_mean:.1f} ({st.arrived_min:.0f}) | {st.age_p99:.2f} |")
    return "\n".join(rows)


def headline(sw: Sweep, scenario: str) -> dict[str, Any]:
    """The figures of the one-line summary of a scenario."""
    per = {c.key: stats(sw.cell_runs(scenario, c.key)) for c in sw.cells}
    per = {k: v for k, v in per.items() if v is not None}
    runs = [r for r in sw.runs if r["scenario"] == scenario]
    worst_d = min(((v.min_d, k) for k, v in per.items() if v.min_d is not None),
                  default=(None, None))
    worst_arr = min(((v.arrived_mean, k) for k, v in per.items()), default=(None, None))
    cmap = {c.key: c for c in sw.cells}
    mild = [k for k, c in cmap.items() if k in per and c.group == "grid"
            and c.delay <= HEADLINE_DELAY + 1e-9 and c.loss <= HEADLINE_LOSS + 1e-9]
    return {
        "scenario": scenario, "cells": len(per), "runs": len(runs),
        "min_d": worst_d[0], "min_d_cell": worst_d[1],
        "collisions": sum(v.collisions for v in per.values()),
        "coll_cells": sorted(k for k, v in per.items() if v.collisions),
        "violations": sum(v.violations for v in per.values()),
        "viol_cells": sorted(k for k, v in per.items() if v.violations),
        "viol_runs": sum(v.viol_runs for v in per.values()),
        "dead_b": sum(v.dead_b for v in per.values()),
        "dead_b_coll": sum(v.dead_b_coll for v in per.values()),
        "viol_mild": sum(per[k].violations for k in mild),
        "arrived_mean": float(np.mean([r["arrived"] / r["can_arrive"] * 100 for r in runs]))
        if runs else None,
        "arrived_worst_cell": worst_arr[1], "arrived_worst": worst_arr[0],
        "under_90": sorted(k for k, v in per.items() if v.arrived_min < 90.0),
        "viol_by_instance": dict(Counter(r["instance"] for r in runs if r["violations"]))
        if scenario == RANDOM else {},
    }


def _cells(keys: Sequence[str], n_cells: int) -> str:
    if len(keys) <= 5:
        return "cells " + ", ".join(keys)
    return f"{len(keys)} of {n_cells} cells"


def summary_line(h: dict[str, Any]) -> str:
    viol = ("0 violations" if not h["violations"] else
            f"{h['violations']} violation pairs in {h['viol_runs']} runs "
            f"({_cells(h['viol_cells'], h['cells'])})")
    if h.get("dead_b"):
        viol += (f" (and {h['dead_b']} pairs not counted: a class-B driving into the robot "
                 "a fault had stopped, a B–B pair)")
    if h.get("viol_by_instance"):
        viol += "; violating runs by crowd: " + ", ".join(
            f"#{k}: {v}" for k, v in sorted(h["viol_by_instance"].items(), key=lambda kv: -kv[1]))
    coll = ("0 collisions" if not h["collisions"] else
            f"{h['collisions']} collision pairs ({_cells(h['coll_cells'], h['cells'])})")
    if h.get("dead_b_coll"):
        coll += f" (and {h['dead_b_coll']} not counted, of the same kind)"
    return (f"{h['scenario']}: {h['cells']} cells, {h['runs']} runs; min distance "
            f"{_f(h['min_d'])} m ({h['min_d_cell']}); {coll}; {viol}; class-A arrived "
            f"{h['arrived_mean']:.1f} % (worst cell {h['arrived_worst_cell']}: "
            f"{h['arrived_worst']:.1f} %)")


def heatmaps(sw: Sweep, img_dir: Path, d_m: float, d_r: float) -> dict[str, Path]:
    """One PNG per metric over the delay × loss grid, one panel per scenario."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import Normalize, TwoSlopeNorm
    from matplotlib.figure import Figure

    img_dir.mkdir(parents=True, exist_ok=True)
    delays = sorted({c.delay for c in sw.cells if c.group == "grid"})
    losses = sorted({c.loss for c in sw.cells if c.group == "grid"})
    by = {(c.delay, c.loss): c.key for c in sw.cells if c.group == "grid"}

    def grid(scen: str, what: Callable[[CellStats], float | None]) -> np.ndarray:
        g = np.full((len(delays), len(losses)), np.nan)
        for i, d in enumerate(delays):
            for j, q in enumerate(losses):
                key = by.get((d, q))
                st = stats(sw.cell_runs(scen, key)) if key else None
                v = what(st) if st is not None else None
                if v is not None:
                    g[i, j] = v
        return g

    metrics = {
        "min_distance": (f"smallest distance over the runs (m); d_m = {d_m:.2f} m",
                         lambda st: st.min_d, "{:.3f}",
                         TwoSlopeNorm(vmin=d_m - 0.2, vcenter=d_m, vmax=d_r + 0.1), "RdYlGn",
                         lambda v: v < d_m),
        "arrivals": ("class-A agents arrived (% of those that can, mean over the runs)",
                     lambda st: st.arrived_mean, "{:.1f}", Normalize(80.0, 100.0), "RdYlGn",
                     lambda v: v < 90.0),
        "violations": ("share of runs with a violation of d_m (%)",
                       lambda st: 100.0 * st.viol_runs / st.runs, "{:.0f}",
                       Normalize(0.0, 100.0), "Reds", lambda v: v > 0.0),
    }
    out = {}
    n = len(sw.scenarios)
    for name, (title, fn, fmt, norm, cm_name, bad) in metrics.items():
        cmap = colormaps[cm_name]
        fig = Figure(figsize=(3.4 * n + 1.2, 3.5), dpi=110, layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, n, squeeze=False)[0]
        im = None
        for ax, scen in zip(axes, sw.scenarios, strict=True):
            g = grid(scen, fn)
            clipped = np.clip(g, norm.vmin, norm.vmax)
            im = ax.imshow(clipped, cmap=cmap, norm=norm, aspect="auto")
            for i in range(g.shape[0]):
                for j in range(g.shape[1]):
                    v = g[i, j]
                    if math.isnan(v):
                        continue
                    r, gg, b, _a = cmap(float(norm(clipped[i, j])))
                    dark = 0.299 * r + 0.587 * gg + 0.114 * b < 0.45
                    ax.text(j, i, fmt.format(v), ha="center", va="center", fontsize=8,
                            color="white" if dark else "black",
                            fontweight="bold" if bad(v) else "normal")
            ax.set_xticks(range(len(losses)), [f"{100 * q:.0f} %" for q in losses])
            ax.set_yticks(range(len(delays)), [f"{d:g} s" for d in delays])
            ax.set_xlabel("Bernoulli loss")
            ax.set_ylabel("delay (jitter = delay/3)")
            ax.set_title(scen, fontsize=10)
        if im is not None:
            fig.colorbar(im, ax=list(axes), shrink=0.85)
        fig.suptitle(title, fontsize=10)
        path = img_dir / f"faults_{name}.png"
        fig.savefig(path)
        out[name] = path
    return out


def section(sw: Sweep, img_dir: Path, rel_img: str, *, quick: bool,
            info: str = "") -> tuple[str, list[dict[str, Any]]]:
    """The Markdown between the markers, and the headline figures per scenario."""
    p = Params()
    pics = heatmaps(sw, img_dir, p.d_m, p.d_r)
    heads = [headline(sw, s) for s in sw.scenarios]
    lines = []
    if info:
        lines.append(info + (" Quick run (`--quick`): rough figures." if quick else "")
                     + f" The sweep took {sw.wall:.0f} s.")
        lines.append("")
    lines.append(f"Seeds {sw.seeds[0]}–{sw.seeds[-1]} ({len(sw.seeds)} per cell; a bundled "
                 "scenario's deterministic cells — ideal channel, faults on the ideal channel — "
                 "run once)" + ("" if sw.duration is None else
                                f", sim.duration = {sw.duration:g} s") + ". Distances below "
                 f"d_m = {p.d_m:g} m, collisions and violations are in bold; with d_m = 2ϱ "
                 "every violation is also a touch, so the two columns agree.")
    lines.append("")
    for h in heads:
        lines.append(f"- {summary_line(h)}.")
    lines.append("")
    for kind, path in pics.items():
        lines.append(f"![{kind}]({rel_img}/{path.name})")
    lines.append("")
    for scen in sw.scenarios:
        lines.append(f"### {scen}")
        lines.append("")
        picks = sorted({v for (s, _i), v in sw.picks.items() if s == scen and v is not None})
        if scen != RANDOM and picks:
            who, at = picks[0]
            lines.append(f"Fault target: `{who}` at t = {at:g} s (first entry into conflict "
                         "of the agent longest in conflict in the fault-free run).")
        elif picks:
            lines.append("Fault target: chosen per crowd the same way (agent longest in "
                         "conflict, at its first entry into conflict).")
        lines.append("")
        lines.append(table(sw, scen, p.d_m))
        lines.append("")
    return "\n".join(lines).rstrip() + "\n", heads


INTRO = """\
# Reliability: stale information, faults and bad input

*(The prose of this file is written by hand; `make faults` rewrites only the
section between the `faults:sweep` markers.)*
"""


def render(text: str | None, body: str) -> str:
    block = f"{START}\n{body.rstrip()}\n{END}"
    if text is None:
        return f"{INTRO}\n## Measured: the fault sweep\n\n{block}\n"
    pat = re.compile(re.escape(START) + r".*?" + re.escape(END), re.S)
    if pat.search(text):
        return pat.sub(lambda _m: block, text, count=1)
    return text.rstrip("\n") + f"\n\n## Measured: the fault sweep\n\n{block}\n"


def save_json(path: Path, sw: Sweep, info: str, quick: bool) -> None:
    """Every run's figures, and what is needed to re-render the section."""
    path.write_text(json.dumps({
        "info": info, "quick": quick, "scenarios": sw.scenarios, "seeds": sw.seeds,
        "cells": [c.key for c in sw.cells], "wall": sw.wall, "duration": sw.duration,
        "picks": {f"{s}:{i}": v for (s, i), v in sw.picks.items()}, "runs": sw.runs,
    }, indent=1))


def load_json(path: Path) -> tuple[Sweep, str, bool]:
    d = json.loads(path.read_text())
    keys = d["cells"]
    by_key = {c.key: c for c in default_cells()}
    sw = Sweep(d["scenarios"], [by_key[k] for k in keys], d["seeds"], list(d["runs"]),
               wall=d["wall"], duration=d["duration"])
    for k, v in d["picks"].items():
        scen, inst = k.rsplit(":", 1)
        sw.picks[(scen, int(inst))] = None if v is None else (v[0], v[1])
    old = [r for r in sw.runs if "uncounted_pairs" not in r]
    if old:
        # its counts still hold a class-B driving into the stopped robot, which
        # summary.json now leaves out (world.safety): its tables would not compare
        raise SystemExit(f"{path}: written before the sweep kept B–B pairs of a stopped "
                         f"robot out of its counts ({len(old)} runs); run the sweep again")
    return sw, d.get("info", ""), bool(d.get("quick", False))


def _machine() -> str:
    try:
        from bench.__main__ import machine

        return machine()
    except Exception:  # the header is decoration; never fail the sweep for it
        return ""


def main(argv: list[str] | None = None) -> int:
    from agent.net import positive

    ap = argparse.ArgumentParser(
        prog="python -m bench.faults",
        description="Fault-injection sweep of zfleet sim; rewrites its section of "
                    "docs/reliability.md and the heat-maps in docs/img/.")
    ap.add_argument("--quick", action="store_true", help="2 seeds, no random crowd (~1 min)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per cell (default 8; quick 2)")
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--scenarios", default=",".join(BUNDLED),
                    help=f"comma-separated bundled names (default {','.join(BUNDLED)})")
    ap.add_argument("--random", action=argparse.BooleanOptionalAction, default=None,
                    help=f"add the random crowd {RANDOM} (default: on, off with --quick)")
    ap.add_argument("--duration", type=positive, default=None, help="override sim.duration (s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-write", action="store_true", help="print the section instead")
    ap.add_argument("--output", type=Path, default=DOC)
    ap.add_argument("--img-dir", type=Path, default=IMG)
    ap.add_argument("--json", type=Path, default=None, help="write every run's figures here")
    ap.add_argument("--from-json", type=Path, default=None, metavar="PATH",
                    help="do not simulate: re-render the section from a --json file")
    ap.add_argument("--note", default="", help="a sentence added to the section's header "
                    "(e.g. which code was measured when not the working tree)")
    args = ap.parse_args(argv)

    n_seeds = args.seeds or (2 if args.quick else 8)
    seeds = list(range(args.first_seed, args.first_seed + n_seeds))
    scenarios = [s for s in args.scenarios.split(",") if s]
    if args.random if args.random is not None else not args.quick:
        scenarios.append(RANDOM)
    cells = quick_cells() if args.quick else default_cells()
    if args.from_json is not None:
        sw, info, quick = load_json(args.from_json)
        args.quick = quick
    else:
        info = " ".join(x for x in (_machine(), args.note.strip()) if x)
        print(f"[faults] {len(scenarios)} scenarios × {len(cells)} cells × {n_seeds} seeds, "
              f"{args.workers} workers", file=sys.stderr, flush=True)
        sw = run_sweep(scenarios, cells, seeds, workers=args.workers, duration=args.duration,
                       progress=lambda m: print(f"[faults] {m}", file=sys.stderr, flush=True))
    try:
        rel = str(args.img_dir.resolve().relative_to(args.output.resolve().parent))
    except ValueError:
        rel = str(args.img_dir.resolve())
    body, heads = section(sw, args.img_dir, rel, quick=args.quick, info=info)
    if args.no_write:
        print(f"{START}\n{body}{END}")
    else:
        out: Path = args.output
        old = out.read_text() if out.exists() else None
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(render(old, body))
        print(f"[faults] wrote {out} and {args.img_dir}/faults_*.png", file=sys.stderr)
    if args.json is not None and args.from_json is None:
        save_json(args.json, sw, info, args.quick)
    for h in heads:
        print(summary_line(h))
    print(f"[faults] done in {sw.wall:.0f} s ({len(sw.runs)} runs)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

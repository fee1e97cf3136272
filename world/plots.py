"""The pictures users expect in `--out`: `trajectories.png` and `min_distance.png`.

`plot_trajectories` draws the paths like the paper's Figs. 7 and 9 (class-A in
colour, class-B in black); `plot_min_distance` draws the smallest A–A and A–B
distance over time against d_m like Figs. 8 and 10.

Headless and side-effect free: only matplotlib's object API (`Figure` with an
Agg canvas) is used, never pyplot, so importing or calling this module neither
switches the global backend nor registers figures that would pile up in memory
across runs. Long or large runs are decimated before drawing so a call stays
well under two seconds for T ≈ 20000 samples and N ≈ 500 agents.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from world.record import Trajectory

__all__ = ["plot_min_distance", "plot_trajectories", "view_box"]

LEGEND_MAX_AGENTS = 12
LABEL_MAX_AGENTS = 30
# Path points per agent are shared out of this budget (with a floor), which bounds
# rendering time independently of T and N.
_PATH_POINT_BUDGET = 400_000
_PATH_POINTS_MIN, _PATH_POINTS_MAX = 200, 4000
# Min-distance series above this many points are reduced to per-bin (min, max) pairs.
_SERIES_POINTS_MAX = 4000
_ARROWS_MAX = 50  # class-B paths that get a direction arrow (more would clutter)
_DPI = 120
_NOT_HOME = (0.85, 0.0, 0.0, 1.0)  # the ring round an agent not home at the end

Obstacle = tuple[float, float, float]


def plot_trajectories(
    traj: Trajectory,
    path: str | os.PathLike[str],
    obstacles: Sequence[Obstacle] = (),
    rho: float | None = None,
    title: str | None = None,
    not_home: Sequence[str] = (),
) -> Path:
    """Draw every agent's path to `path` (PNG, or any format by its suffix).

    Class-A: own colour, circle at the start, x at the goal. Class-B: black,
    dashed. The final pose is a disc of radius `rho` with a heading tick (a dot
    if `rho` is None). Obstacles are (cx, cy, radius) grey discs. Legend only
    for ≤ 12 agents, id labels at the starts for ≤ 30. The agents in `not_home`
    (ids; summary.json's not_converged) get a red ring round their final pose and
    are counted in the title. Returns the path.
    """
    rho = _check_rho(rho)
    obs = _check_obstacles(obstacles)
    n = traj.n_agents
    unknown = sorted(set(not_home) - set(traj.ids))
    if unknown:
        raise ValueError(f"plot_trajectories: not_home names agents not in the trajectory: "
                         f"{', '.join(unknown)}")
    # (every id is known, so a mask exists only with someone in it)
    short = np.isin(np.asarray(traj.ids), list(not_home)) if len(not_home) else None
    is_a = traj.is_class_a
    colors = _agent_colors(is_a)
    starts = traj.starts[:, :2]
    final = traj.poses[-1] if traj.t.shape[0] else traj.starts
    goals = traj.goals[:, :2]
    has_goal = np.all(np.isfinite(goals), axis=1)

    fig = Figure(figsize=(8.0, 8.0), dpi=_DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()

    if obs.shape[0]:
        _discs(ax, obs[:, :2], 2 * obs[:, 2], "0.6", "0.35", 0.8, 1)

    xy = _decimate_paths(traj.poses[:, :, :2], n)  # (T', N, 2)
    if xy.shape[0] >= 2:
        segs = np.swapaxes(xy, 0, 1)  # (N, T', 2)
        ax.add_collection(
            LineCollection(list(segs[is_a]), colors=colors[is_a], linewidths=1.2, zorder=2)
        )
        ax.add_collection(
            LineCollection(list(segs[~is_a]), colors="k", linewidths=1.2, linestyles="--", zorder=2)
        )

    marker_size = 30.0 if n <= 100 else 12.0
    ax.scatter(
        starts[:, 0],
        starts[:, 1],
        s=marker_size,
        marker="o",
        facecolors="none",
        edgecolors=colors,
        linewidths=1.2,
        zorder=4,
    )
    ax.scatter(
        goals[has_goal, 0],
        goals[has_goal, 1],
        s=marker_size * 1.5,
        marker="x",
        c=colors[has_goal],
        linewidths=1.5,
        zorder=4,
    )

    if rho is not None:
        face = colors.copy()
        face[:, 3] = 0.25
        _discs(ax, final[:, :2], np.full(n, 2 * rho), face, colors, 1.0, 3)
        tip = final[:, :2] + rho * np.column_stack((np.cos(final[:, 2]), np.sin(final[:, 2])))
        ax.add_collection(
            LineCollection(
                np.stack((final[:, :2], tip), axis=1), colors=colors, linewidths=1.0, zorder=3
            )
        )
    else:
        ax.scatter(final[:, 0], final[:, 1], s=marker_size * 0.6, c=colors, zorder=3)

    if short is not None:
        if rho is None:
            ax.scatter(final[short, 0], final[short, 1], s=marker_size * 6.0, marker="o",
                       facecolors="none", edgecolors=_NOT_HOME, linewidths=2.0, zorder=6)
        else:
            _discs(ax, final[short, :2], np.full(int(short.sum()), 3.0 * rho), "none",
                   _NOT_HOME, 2.0, 6)

    if n <= LABEL_MAX_AGENTS:
        for i, name in enumerate(traj.ids):
            ax.annotate(
                name,
                xy=(starts[i, 0], starts[i, 1]),
                xytext=(4, 4),
                textcoords="offset points",
                fontsize=7,
                color="0.15",
                zorder=5,
            )

    if 0 < n <= LEGEND_MAX_AGENTS:
        handles: list[Line2D | Patch] = [
            Line2D(
                [],
                [],
                color=colors[i],
                linestyle="-" if is_a[i] else "--",
                label=f"{name} ({traj.classes[i]})",
            )
            for i, name in enumerate(traj.ids)
        ]
        if obs.shape[0]:
            handles.append(Patch(facecolor="0.6", edgecolor="0.35", label="obstacle"))
        ax.legend(
            handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False
        )

    lo, hi = view_box(xy, starts, goals, final[:, :2], is_a, obs, rho or 0.0)
    if lo is not None:
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        if xy.shape[0] >= 2 and 0 < int((~is_a).sum()) <= _ARROWS_MAX:
            _class_b_arrows(ax, xy[:, ~is_a], lo, hi)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    n_a = int(is_a.sum())
    if title is None:
        title = f"Trajectories: {n_a} class-A" + (f", {n - n_a} class-B (black)" if n > n_a else "")
    if short is not None:
        title += f"; {int(short.sum())} not home (red rings)"
    ax.set_title(title)
    return _save(fig, path)


def plot_min_distance(
    traj: Trajectory,
    path: str | os.PathLike[str],
    d_m: float,
    rho: float | None = None,
    title: str | None = None,
) -> Path:
    """Draw the smallest A–A and A–B centre distance over time to `path`.

    Horizontal lines at d_m ("d_m") and, if `rho` is given, at 2ρ ("contact").
    A series that is NaN throughout (no such pair) is listed as "no pair" in
    the legend instead of drawn. Long series are reduced to per-bin min/max, so
    every dip stays visible. Returns the path.
    """
    d_m = float(d_m)
    if not (math.isfinite(d_m) and d_m > 0):
        raise ValueError(f"d_m must be a finite positive distance, got {d_m}")
    rho = _check_rho(rho)

    fig = Figure(figsize=(8.0, 4.5), dpi=_DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()

    top = max(d_m, 2 * rho if rho is not None else 0.0)
    t = traj.t_min
    for series, label, color in ((traj.d_aa, "A–A", "C0"), (traj.d_ab, "A–B", "C1")):
        finite = np.isfinite(series)
        if not finite.any():
            ax.plot([], [], color=color, label=f"{label}: no pair")
            continue
        k = int(np.argmin(np.where(finite, series, np.inf)))
        tt, dd = _decimate_min_max(t, series)
        ax.plot(
            tt,
            dd,
            color=color,
            linewidth=1.0,
            label=f"{label} (min {series[k]:.3f} m at t = {t[k]:.2f} s)",
        )
        ax.plot([t[k]], [series[k]], marker="v", color=color, markersize=5)
        top = max(top, float(np.max(series[finite])))

    ax.axhline(d_m, color="r", linestyle="--", linewidth=1.0, label=f"d_m = {d_m:g} m")
    if rho is not None:
        ax.axhline(
            2 * rho, color="k", linestyle=":", linewidth=1.0, label=f"contact (2ρ = {2 * rho:g} m)"
        )
    if t.shape[0] == 0:
        ax.text(0.5, 0.5, "no samples", transform=ax.transAxes, ha="center", va="center")
    elif t[-1] > t[0]:
        ax.set_xlim(t[0], t[-1])
    ax.set_ylim(0.0, 1.08 * top)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (m)")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title if title is not None else "Smallest pairwise distance")
    return _save(fig, path)


def _discs(ax, centres: np.ndarray, diameters: np.ndarray, face, edge, width: float,
           z: int) -> None:
    """Circles of the given diameters (m, data units) at ``centres`` (k, 2)."""
    ax.add_collection(
        EllipseCollection(
            diameters,
            diameters,
            np.zeros(len(diameters)),
            units="xy",
            offsets=centres,
            offset_transform=ax.transData,
            facecolors=face,
            edgecolors=edge,
            linewidths=width,
            zorder=z,
        )
    )


def _check_rho(rho: float | None) -> float | None:
    if rho is None:
        return None
    rho = float(rho)
    if not (math.isfinite(rho) and rho > 0):
        raise ValueError(f"rho must be a finite positive radius or None, got {rho}")
    return rho


def _check_obstacles(obstacles: Sequence[Obstacle]) -> np.ndarray:
    obs = np.array(list(obstacles), dtype=np.float64)
    if obs.size == 0:
        return np.empty((0, 3))
    if obs.ndim != 2 or obs.shape[1] != 3:
        raise ValueError(f"obstacles must be a sequence of (cx, cy, radius), got shape {obs.shape}")
    if not np.all(np.isfinite(obs)) or np.any(obs[:, 2] < 0):
        raise ValueError("obstacles must have finite centres and radii >= 0")
    return obs


def _agent_colors(is_a: np.ndarray) -> np.ndarray:
    """(N, 4) RGBA: distinct colours for class-A in order, black for class-B."""
    n_a = int(is_a.sum())
    if n_a <= 10:
        cmap_colors = colormaps["tab10"](np.arange(max(n_a, 1)))
    elif n_a <= 20:
        cmap_colors = colormaps["tab20"](np.arange(n_a))
    else:
        # Avoid the darkest end of turbo, which is hard to tell from class-B black.
        cmap_colors = colormaps["turbo"](np.linspace(0.08, 0.95, n_a))
    out = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (is_a.shape[0], 1))
    out[is_a] = cmap_colors[:n_a]
    return out


def _decimate_paths(xy: np.ndarray, n: int) -> np.ndarray:
    """Every k-th sample (first and last always kept), within the point budget."""
    n_samples = xy.shape[0]
    per_agent = min(_PATH_POINTS_MAX, max(_PATH_POINTS_MIN, _PATH_POINT_BUDGET // max(n, 1)))
    if n_samples <= per_agent:
        return xy
    last = n_samples - 1
    idx = np.unique(np.append(np.linspace(0, last, per_agent).astype(np.intp), last))
    return xy[idx]


def _decimate_min_max(t: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-bin (min, max) pairs in time order; a bin that is all NaN stays NaN (a gap)."""
    m = t.shape[0]
    if m <= _SERIES_POINTS_MAX:
        return t, d
    bins = _SERIES_POINTS_MAX // 2
    edges = np.linspace(0, m, bins + 1).astype(np.intp)
    tt = np.empty(2 * bins)
    dd = np.empty(2 * bins)
    for b in range(bins):
        lo, hi = edges[b], edges[b + 1]
        seg = d[lo:hi]
        fin = np.isfinite(seg)
        tt[2 * b], tt[2 * b + 1] = t[lo], t[hi - 1]
        if not fin.any():
            dd[2 * b] = dd[2 * b + 1] = np.nan
            continue
        cand = np.where(fin, seg, np.inf)
        i_min = int(np.argmin(cand))
        i_max = int(np.argmax(np.where(fin, seg, -np.inf)))
        first, second = sorted((i_min, i_max))
        tt[2 * b], tt[2 * b + 1] = t[lo + first], t[lo + second]
        dd[2 * b], dd[2 * b + 1] = seg[first], seg[second]
    return tt, dd


def view_box(xy: np.ndarray, starts: np.ndarray, goals: np.ndarray, final: np.ndarray,
             is_a: np.ndarray, obs: np.ndarray, pad: float
             ) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
    """The plotted area (lo, hi), each (x, y) in metres: what the class-A agents
    did (their paths, starts, goals and final poses) and the obstacles, with a
    margin. Class-B agents drive on regardless of the crowd (the bundled
    paper-20-classB's cross 45 m in 150 s) and would shrink the crowd to a corner;
    their paths are clipped at the edge instead. Only with no class-A agent do
    they set the area. ``xy`` is (T, N, 2), the others (N, 2); NaN goals are
    skipped."""
    sel = is_a if is_a.any() else np.ones_like(is_a)
    pts = [xy[:, sel].reshape(-1, 2), starts[sel], goals[sel], final[sel]]
    if obs.shape[0]:
        r = obs[:, 2:3]
        pts += [obs[:, :2] - r, obs[:, :2] + r]
    pts = [p for p in pts if p.size]
    if not pts:
        return None, None
    allp = np.concatenate(pts, axis=0)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if allp.shape[0] == 0:
        return None, None
    lo = allp.min(axis=0) - pad
    hi = allp.max(axis=0) + pad
    margin = np.maximum(0.05 * (hi - lo), 0.5)
    return lo - margin, hi + margin


def _class_b_arrows(ax, xy_b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """An arrowhead on each class-B path where it passes nearest the middle of the
    view: with the path clipped, its start marker may be out of sight. ``xy_b`` is
    (T, N_B, 2)."""
    mid = 0.5 * (lo + hi)
    for k in range(xy_b.shape[1]):
        p = xy_b[:, k]
        ok = np.all(np.isfinite(p), axis=1)
        if ok.sum() < 2:
            continue
        d2 = np.where(ok, ((p - mid) ** 2).sum(axis=1), np.inf)
        i = int(np.argmin(d2))
        if not np.all((p[i] >= lo) & (p[i] <= hi)):
            continue  # it never crosses the view
        step = np.abs(p - p[i]).max(axis=1)
        later = np.nonzero(ok & (step > 1e-9) & (np.arange(p.shape[0]) > i))[0]
        earlier = np.nonzero(ok & (step > 1e-9) & (np.arange(p.shape[0]) < i))[0]
        if later.size:
            a, b = p[i], p[later[0]]
        elif earlier.size:
            a, b = p[earlier[-1]], p[i]
        else:
            continue  # a class-B standing still: no direction to show
        # a short arrow along the path, its head at the nearest point to the middle
        u = (b - a) / np.linalg.norm(b - a)
        tail = p[i] - 1e-3 * (hi - lo).max() * u
        ax.annotate("", xy=(p[i, 0], p[i, 1]), xytext=(tail[0], tail[1]),
                    arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.2,
                                "mutation_scale": 14}, zorder=4)


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fmt = out.suffix.lstrip(".").lower() or "png"
    # Write then rename: a run killed mid-save must not leave a truncated picture.
    tmp = out.with_name(out.name + ".tmp")
    try:
        fig.savefig(tmp, format=fmt, bbox_inches="tight")
        os.replace(tmp, out)
    finally:
        fig.clear()
        tmp.unlink(missing_ok=True)
    return out

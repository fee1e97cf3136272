"""The safety record of a run: poses over time and the smallest pairwise distance.

Owns the `TrajectoryRecorder` that both the in-process simulator and the world
process feed, the immutable `Trajectory` it produces, and the trajectory files
users get in `--out` (`trajectory.npz`, exact; `trajectory.csv`, long format for
users without numpy).

Two independent series are kept, because they are sampled at different rates:

- poses `(T, N, 3)` at times `t (T,)`, sampled at whatever rate the caller
  chooses for pictures and files;
- the smallest class-A–class-A and class-A–class-B centre distance `d_aa`,
  `d_ab` at times `t_min (M,)`, sampled at every integration step, since
  summary.json's `min_distance` is defined on every step (a dip between two
  pose samples must not be lost). NaN means "no such pair at that instant".

Lengths in metres, angles in radians, times in simulated seconds.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "CLASSES",
    "FORMAT_VERSION",
    "Trajectory",
    "TrajectoryRecorder",
    "load_trajectory",
    "save_trajectory",
    "save_trajectory_csv",
]

CLASSES = ("A", "B")
FORMAT_VERSION = 1  # of trajectory.npz; bump when keys or meanings change
NPZ_NAME = "trajectory.npz"
CSV_NAME = "trajectory.csv"
_NPZ_KEYS = ("version", "ids", "classes", "goals", "starts", "t", "poses", "t_min", "d_aa", "d_ab")
CSV_HEADER = ("t", "id", "class", "x", "y", "theta")

_MIN_CAPACITY = 64


def _frozen(a: np.ndarray) -> np.ndarray:
    # A frozen dataclass holding writable arrays would only be frozen in name.
    a.setflags(write=False)
    return a


@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """A finished record (read-only arrays).

    ids, classes: per agent, in the recorder's order ("A" or "B").
    goals: (N, 3) x, y, theta; NaN rows for agents without a goal.
    starts: (N, 3) x, y, theta.
    t: (T,) pose sample times; poses: (T, N, 3).
    t_min: (M,) min-distance sample times; d_aa, d_ab: (M,), NaN = no such pair.
    """

    ids: tuple[str, ...]
    classes: tuple[str, ...]
    goals: np.ndarray
    starts: np.ndarray
    t: np.ndarray
    poses: np.ndarray
    t_min: np.ndarray
    d_aa: np.ndarray
    d_ab: np.ndarray

    def __post_init__(self) -> None:
        ids, classes = _check_ids_classes(self.ids, self.classes)
        n = len(ids)
        goals = _as_agent_array("goals", self.goals, n)
        starts = _as_agent_array("starts", self.starts, n)
        t = np.array(self.t, dtype=np.float64)
        poses = np.array(self.poses, dtype=np.float64)
        t_min = np.array(self.t_min, dtype=np.float64)
        d_aa = np.array(self.d_aa, dtype=np.float64)
        d_ab = np.array(self.d_ab, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"t must be (T,), got {t.shape}")
        if poses.shape != (t.shape[0], n, 3):
            raise ValueError(
                f"poses must be (T, N, 3) with T={t.shape[0]}, N={n}, got {poses.shape}"
            )
        if t_min.ndim != 1:
            raise ValueError(f"t_min must be (M,), got {t_min.shape}")
        for name, d in (("d_aa", d_aa), ("d_ab", d_ab)):
            if d.shape != t_min.shape:
                raise ValueError(f"{name} must be (M,) with M={t_min.shape[0]}, got {d.shape}")
        for name, value in (
            ("ids", ids),
            ("classes", classes),
            ("goals", _frozen(goals)),
            ("starts", _frozen(starts)),
            ("t", _frozen(t)),
            ("poses", _frozen(poses)),
            ("t_min", _frozen(t_min)),
            ("d_aa", _frozen(d_aa)),
            ("d_ab", _frozen(d_ab)),
        ):
            object.__setattr__(self, name, value)

    @property
    def n_agents(self) -> int:
        return len(self.ids)

    @property
    def is_class_a(self) -> np.ndarray:
        """(N,) bool mask of the class-A agents."""
        return np.array([c == "A" for c in self.classes], dtype=bool)


class _Series:
    """A growable (capacity, *shape) float64 buffer; doubling keeps appends amortised O(1)."""

    __slots__ = ("_buf", "_n", "_tail")

    def __init__(self, shape: tuple[int, ...], capacity: int) -> None:
        self._buf = np.empty((max(capacity, _MIN_CAPACITY), *shape), dtype=np.float64)
        self._n = 0
        self._tail: float = math.nan  # the last scalar appended (last(), without numpy)

    def __len__(self) -> int:
        return self._n

    def append(self, row: np.ndarray | float) -> None:
        if self._n == self._buf.shape[0]:
            grown = np.empty((2 * self._buf.shape[0], *self._buf.shape[1:]), dtype=np.float64)
            grown[: self._n] = self._buf[: self._n]
            self._buf = grown
        self._buf[self._n] = row
        self._n += 1
        if self._buf.ndim == 1:
            self._tail = float(row)

    def last(self) -> float:
        """The last value of a series of scalars."""
        return self._tail

    def snapshot(self) -> np.ndarray:
        return self._buf[: self._n].copy()


class TrajectoryRecorder:
    """Accumulates a run's poses and min-distance series; `finish()` returns a snapshot.

    Times in each series must be finite and non-decreasing (a clock going
    backwards is a bug upstream, better caught here than in a plot).
    `finish()` copies, so recording may continue after it.
    """

    def __init__(
        self,
        ids: Sequence[str],
        classes: Sequence[str],
        goals: np.ndarray,
        starts: np.ndarray,
        capacity_hint: int = 0,
    ) -> None:
        self._ids, self._classes = _check_ids_classes(ids, classes)
        n = len(self._ids)
        self._goals = _as_agent_array("goals", goals, n)
        self._starts = _as_agent_array("starts", starts, n)
        if not np.all(np.isfinite(self._starts)):
            raise ValueError("starts must be finite")
        if np.any(np.isinf(self._goals)):
            raise ValueError("goals must be finite or NaN (no goal)")
        if int(capacity_hint) < 0:
            raise ValueError(f"capacity_hint must be >= 0, got {capacity_hint}")
        cap = int(capacity_hint)
        self._t = _Series((), cap)
        self._poses = _Series((n, 3), cap)
        self._t_min = _Series((), cap)
        self._d_aa = _Series((), cap)
        self._d_ab = _Series((), cap)

    @property
    def ids(self) -> tuple[str, ...]:
        return self._ids

    @property
    def classes(self) -> tuple[str, ...]:
        return self._classes

    @property
    def n_agents(self) -> int:
        return len(self._ids)

    @property
    def n_poses(self) -> int:
        """Number of pose samples so far (T)."""
        return len(self._t)

    @property
    def n_min_distance(self) -> int:
        """Number of min-distance samples so far (M)."""
        return len(self._t_min)

    def add_pose(self, t: float, poses: np.ndarray) -> None:
        """Append the (N, 3) true poses x, y, theta at time t."""
        t = _check_time("t", t, self._t)
        p = np.asarray(poses, dtype=np.float64)
        n = len(self._ids)
        if p.shape != (n, 3):
            raise ValueError(f"poses must be (N, 3) with N={n}, got {p.shape}")
        if not np.isfinite(p).all():
            bad = [self._ids[i] for i in np.flatnonzero(~np.all(np.isfinite(p), axis=1))]
            raise ValueError(f"poses must be finite; not finite at t={t} for {bad[:5]}")
        self._t.append(t)
        self._poses.append(p)

    def add_min_distance(self, t: float, d_aa: float, d_ab: float) -> None:
        """Append the smallest A–A and A–B centre distance at time t (NaN = no such pair)."""
        # Validate everything before appending anything, so a rejected sample
        # cannot leave the three arrays with different lengths.
        t = _check_time("t", t, self._t_min)
        aa = _check_distance("d_aa", d_aa)
        ab = _check_distance("d_ab", d_ab)
        self._t_min.append(t)
        self._d_aa.append(aa)
        self._d_ab.append(ab)

    def finish(self) -> Trajectory:
        return Trajectory(
            ids=self._ids,
            classes=self._classes,
            goals=self._goals.copy(),
            starts=self._starts.copy(),
            t=self._t.snapshot(),
            poses=self._poses.snapshot(),
            t_min=self._t_min.snapshot(),
            d_aa=self._d_aa.snapshot(),
            d_ab=self._d_ab.snapshot(),
        )


def save_trajectory(traj: Trajectory, path: str | os.PathLike[str]) -> Path:
    """Write `traj` as compressed npz to `path`, or to `path/trajectory.npz` if
    `path` is a directory or has no suffix (parents are created).

    Keys: version, ids, classes (unicode arrays), goals, starts, t, poses, t_min,
    d_aa, d_ab (float64). Written to a temporary file and renamed, so a reader
    never sees half a file. Returns the file's path.
    """
    out = _target(path, NPZ_NAME)
    tmp = out.with_name(out.name + ".tmp")
    # A file object stops numpy from appending ".npz" to the temporary name.
    with open(tmp, "wb") as f:
        np.savez_compressed(
            f,
            version=np.array(FORMAT_VERSION),
            ids=np.array(traj.ids, dtype=np.str_),
            classes=np.array(traj.classes, dtype=np.str_),
            goals=traj.goals,
            starts=traj.starts,
            t=traj.t,
            poses=traj.poses,
            t_min=traj.t_min,
            d_aa=traj.d_aa,
            d_ab=traj.d_ab,
        )
    os.replace(tmp, out)
    return out


def load_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """Read a file written by `save_trajectory` (a directory or suffix-less path
    means its `trajectory.npz`)."""
    p = Path(path)
    if p.is_dir() or not p.suffix:
        p = p / NPZ_NAME
    with np.load(p, allow_pickle=False) as z:
        missing = [k for k in _NPZ_KEYS if k not in z.files]
        if missing:
            raise ValueError(f"{p}: not a trajectory file, missing {missing}")
        version = int(z["version"])
        if version != FORMAT_VERSION:
            raise ValueError(f"{p}: trajectory format version {version}, expected {FORMAT_VERSION}")
        return Trajectory(
            ids=tuple(str(s) for s in z["ids"]),
            classes=tuple(str(s) for s in z["classes"]),
            goals=z["goals"],
            starts=z["starts"],
            t=z["t"],
            poses=z["poses"],
            t_min=z["t_min"],
            d_aa=z["d_aa"],
            d_ab=z["d_ab"],
        )


def save_trajectory_csv(traj: Trajectory, path: str | os.PathLike[str]) -> Path:
    """Write the poses in long format, one row per (sample, agent): `t,id,class,x,y,theta`.

    `path` is a file, or a directory / suffix-less path to get `trajectory.csv`
    (parents are created). Floats are written
    as Python's shortest round-trip repr, so the CSV is as exact as the npz.
    Rows are ordered by time, then in the recorder's agent order.
    """
    out = _target(path, CSV_NAME)
    tmp = out.with_name(out.name + ".tmp")
    ids, classes = traj.ids, traj.classes
    t_list = traj.t.tolist()
    # tolist() yields Python floats, whose repr csv writes; far faster than per-item numpy.
    poses = traj.poses.tolist()
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(CSV_HEADER)
        for t, row in zip(t_list, poses, strict=True):
            w.writerows(
                (t, i, c, x, y, th) for i, c, (x, y, th) in zip(ids, classes, row, strict=True)
            )
    os.replace(tmp, out)
    return out


def _target(path: str | os.PathLike[str], default_name: str) -> Path:
    p = Path(path)
    # A suffix-less path is a run directory even before it exists, so that
    # save_trajectory(t, out) and save_trajectory_csv(t, out) cannot both
    # write (and clobber) one file named like the directory.
    if p.is_dir() or not p.suffix:
        p = p / default_name
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def _check_ids_classes(
    ids: Sequence[str], classes: Sequence[str]
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    if isinstance(ids, str) or isinstance(classes, str):
        raise TypeError("ids and classes must be sequences of str, not a str")
    ids_t = tuple(ids)
    classes_t = tuple(classes)
    if not all(isinstance(i, str) and i for i in ids_t):
        raise ValueError("ids must be non-empty strings")
    if len(set(ids_t)) != len(ids_t):
        dup = sorted({i for i in ids_t if ids_t.count(i) > 1})
        raise ValueError(f"ids must be unique, duplicated: {dup}")
    if len(classes_t) != len(ids_t):
        raise ValueError(f"classes must have one entry per id ({len(ids_t)}), got {len(classes_t)}")
    bad = sorted({c for c in classes_t if c not in CLASSES}, key=str)
    if bad:
        raise ValueError(f"classes must be 'A' or 'B', got {bad}")
    return ids_t, classes_t


def _as_agent_array(name: str, a: np.ndarray, n: int) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    if n == 0 and arr.size == 0:
        arr = arr.reshape(0, 3)
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must be (N, 3) with N={n}, got {arr.shape}")
    return arr


def _check_time(name: str, t: float, series: _Series) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"{name} must be finite, got {t}")
    if len(series) and t < series.last():
        raise ValueError(f"{name} must not decrease: {t} after {series.last()}")
    return t


def _check_distance(name: str, d: float) -> float:
    d = float(d)
    # NaN is meaningful ("no such pair"); inf or negative never is.
    if not math.isnan(d) and not (0.0 <= d < math.inf):
        raise ValueError(f"{name} must be a finite distance >= 0 or NaN (no pair), got {d}")
    return d

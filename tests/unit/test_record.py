"""Unit tests for world.record (the trajectory recorder and its files) and world.plots."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from matplotlib.image import imread

from world.plots import (
    _class_b_arrows,
    _decimate_min_max,
    plot_min_distance,
    plot_trajectories,
    view_box,
)
from world.record import (
    Trajectory,
    TrajectoryRecorder,
    load_trajectory,
    save_trajectory,
    save_trajectory_csv,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NAN3 = [math.nan, math.nan, math.nan]


def _recorder(n_a: int = 3, n_b: int = 1, capacity_hint: int = 0) -> TrajectoryRecorder:
    ids = [f"a{i:02d}" for i in range(n_a)] + [f"b{i:02d}" for i in range(n_b)]
    classes = ["A"] * n_a + ["B"] * n_b
    starts = np.array([[float(i), 0.0, 0.0] for i in range(n_a + n_b)]).reshape(-1, 3)
    goals = np.array([[float(i), 5.0, 1.0] for i in range(n_a)] + [NAN3] * n_b).reshape(-1, 3)
    return TrajectoryRecorder(ids, classes, goals, starts, capacity_hint=capacity_hint)


def _filled(n_a: int = 3, n_b: int = 1, steps: int = 200, nan_ab: bool = False) -> Trajectory:
    rec = _recorder(n_a, n_b)
    n = n_a + n_b
    for k in range(steps):
        t = 0.05 * k
        s = k / max(steps - 1, 1)
        poses = np.column_stack(
            (np.arange(n) + 0.5 * np.sin(3 * s), 5.0 * s * np.ones(n), np.full(n, 1.0 + s))
        )
        rec.add_pose(t, poses)
        for j in range(5):  # min distance sampled 5x as often as poses
            d = 1.0 + 0.2 * math.cos(t + 0.01 * j)
            rec.add_min_distance(
                t + 0.01 * j, d if n_a >= 2 else math.nan, math.nan if nan_ab else d + 0.1
            )
    return rec.finish()


def _assert_png(path, min_side: int = 100) -> None:
    assert path.exists() and path.stat().st_size > 0
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] >= min_side and img.shape[1] >= min_side


# --- recorder -------------------------------------------------------------------------


def test_growth_beyond_capacity_keeps_every_sample_in_order():
    rec = _recorder(2, 1, capacity_hint=1)
    rng = np.random.default_rng(0)
    expected = rng.normal(size=(1000, 3, 3))
    for k in range(1000):
        rec.add_pose(float(k), expected[k])
        rec.add_min_distance(k / 10, k + 0.5, math.nan)
    assert rec.n_poses == 1000 and rec.n_min_distance == 1000
    traj = rec.finish()
    np.testing.assert_array_equal(traj.t, np.arange(1000.0))
    np.testing.assert_array_equal(traj.poses, expected)
    np.testing.assert_array_equal(traj.t_min, np.arange(1000) / 10)
    np.testing.assert_array_equal(traj.d_aa, np.arange(1000) + 0.5)
    assert np.isnan(traj.d_ab).all()


def test_finish_arrays_shapes_and_independent_series():
    rec = _recorder(3, 1)
    rec.add_pose(0.0, np.zeros((4, 3)))
    for k in range(7):
        rec.add_min_distance(0.01 * k, 1.0, 2.0)
    traj = rec.finish()
    assert traj.ids == ("a00", "a01", "a02", "b00")
    assert traj.classes == ("A", "A", "A", "B")
    assert traj.t.shape == (1,) and traj.poses.shape == (1, 4, 3)
    assert traj.t_min.shape == traj.d_aa.shape == traj.d_ab.shape == (7,)
    assert np.isnan(traj.goals[3]).all() and np.isfinite(traj.goals[:3]).all()
    np.testing.assert_array_equal(traj.is_class_a, [True, True, True, False])
    assert traj.poses.dtype == np.float64


def test_finish_is_a_read_only_snapshot_and_recording_may_continue():
    rec = _recorder(1, 0)
    rec.add_pose(0.0, [[0.0, 0.0, 0.0]])
    first = rec.finish()
    with pytest.raises(ValueError):
        first.poses[0, 0, 0] = 1.0
    rec.add_pose(1.0, [[1.0, 0.0, 0.0]])
    assert first.t.shape == (1,)
    assert rec.finish().t.shape == (2,)


def test_empty_recorder_finishes_to_empty_series():
    traj = _recorder(2, 0).finish()
    assert traj.t.shape == (0,) and traj.poses.shape == (0, 2, 3)
    assert traj.t_min.shape == (0,)


@pytest.mark.parametrize("shape", [(3, 3), (4, 2), (4,), (4, 3, 1)])
def test_pose_shape_error_names_expected_and_actual(shape):
    rec = _recorder(3, 1)
    with pytest.raises(ValueError, match=r"poses must be \(N, 3\) with N=4, got "):
        rec.add_pose(0.0, np.zeros(shape))
    assert rec.n_poses == 0


def test_constructor_shape_and_value_errors():
    with pytest.raises(ValueError, match="goals must be"):
        TrajectoryRecorder(["a"], ["A"], np.zeros((2, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="starts must be"):
        TrajectoryRecorder(["a"], ["A"], np.zeros((1, 3)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="classes must be 'A' or 'B'"):
        TrajectoryRecorder(["a"], ["C"], np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="unique"):
        TrajectoryRecorder(["a", "a"], ["A", "A"], np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="one entry per id"):
        TrajectoryRecorder(["a", "b"], ["A"], np.zeros((2, 3)), np.zeros((2, 3)))


def test_nan_distances_accepted_but_bad_values_rejected():
    rec = _recorder(1, 0)
    rec.add_min_distance(0.0, math.nan, math.nan)
    rec.add_min_distance(0.0, math.nan, 0.5)  # same instant twice is fine
    with pytest.raises(ValueError, match="d_aa"):
        rec.add_min_distance(1.0, math.inf, 1.0)
    with pytest.raises(ValueError, match="d_ab"):
        rec.add_min_distance(1.0, 1.0, -0.1)
    with pytest.raises(ValueError, match="must not decrease"):
        rec.add_min_distance(-1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        rec.add_pose(math.nan, [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="finite"):
        rec.add_pose(0.0, [[math.nan, 0.0, 0.0]])
    traj = rec.finish()
    assert traj.t_min.shape == (2,) and np.isnan(traj.d_aa).all()
    assert traj.d_ab[1] == 0.5


# --- files ----------------------------------------------------------------------------


def test_npz_round_trip_is_exact(tmp_path):
    traj = _filled(3, 2, steps=50, nan_ab=False)
    out = save_trajectory(traj, tmp_path / "run" / "trajectory.npz")
    assert out == tmp_path / "run" / "trajectory.npz" and out.exists()
    back = load_trajectory(out)
    assert back.ids == traj.ids and back.classes == traj.classes
    assert all(isinstance(i, str) for i in back.ids)
    for name in ("goals", "starts", "t", "poses", "t_min", "d_aa", "d_ab"):
        a, b = getattr(traj, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)  # NaN == NaN here, bit-exact floats otherwise
    # A directory stands for its trajectory.npz.
    assert load_trajectory(tmp_path / "run").ids == traj.ids
    assert save_trajectory(traj, tmp_path / "run") == out


def test_npz_stores_ids_as_unicode_arrays(tmp_path):
    out = save_trajectory(_filled(2, 1, steps=3), tmp_path / "t.npz")
    with np.load(out, allow_pickle=False) as z:
        assert z["ids"].dtype.kind == "U" and z["classes"].dtype.kind == "U"


def test_load_rejects_foreign_npz(tmp_path):
    p = tmp_path / "other.npz"
    np.savez_compressed(p, x=np.zeros(3))
    with pytest.raises(ValueError, match="missing"):
        load_trajectory(p)


def test_csv_header_row_count_and_values(tmp_path):
    traj = _filled(3, 1, steps=20)
    out = save_trajectory_csv(traj, tmp_path / "out")  # a run directory, not yet existing
    assert out == tmp_path / "out" / "trajectory.csv"
    assert save_trajectory(traj, tmp_path / "out") == tmp_path / "out" / "trajectory.npz"
    assert save_trajectory_csv(traj, tmp_path / "new" / "t.csv").exists()  # parents made
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "id", "class", "x", "y", "theta"]
    assert len(rows) == 1 + 20 * 4
    assert rows[4][1:3] == ["b00", "B"]
    t, x, y, th = (float(rows[5][k]) for k in (0, 3, 4, 5))
    assert (t, x, y, th) == (traj.t[1], *traj.poses[1, 0])  # shortest repr round-trips


# --- plots ----------------------------------------------------------------------------


def test_plots_for_mixed_fleet_with_obstacles(tmp_path):
    traj = _filled(4, 2, steps=300)
    obstacles = [(1.0, 2.0, 0.3), (2.5, 3.0, 0.1)]
    p = plot_trajectories(
        traj, tmp_path / "a" / "trajectories.png", obstacles=obstacles, rho=0.4, title="mixed"
    )
    q = plot_min_distance(traj, tmp_path / "a" / "min_distance.png", d_m=0.8, rho=0.4)
    assert p == tmp_path / "a" / "trajectories.png"
    _assert_png(p)
    _assert_png(q)


@pytest.mark.parametrize("rho", [0.4, None])
def test_agents_not_home_get_a_red_ring_at_their_final_pose(tmp_path, rho):
    traj = _filled(3, 1, steps=100)
    plain = imread(plot_trajectories(traj, tmp_path / "plain.png", rho=rho, title="t"))
    same = imread(plot_trajectories(traj, tmp_path / "same.png", rho=rho, title="t",
                                    not_home=[]))
    ringed = imread(plot_trajectories(traj, tmp_path / "ring.png", rho=rho, title="t",
                                      not_home=[traj.ids[1]]))
    assert np.array_equal(plain, same)
    assert plain.shape == ringed.shape
    changed = np.any(np.abs(plain - ringed) > 0.1, axis=2)
    assert changed.any()
    # the new pixels are the ring's red, plus the title's count
    new = ringed[changed][:, :3]
    red = (new[:, 0] > 0.7) & (new[:, 1] < 0.3) & (new[:, 2] < 0.3)
    assert red.sum() > 50
    with pytest.raises(ValueError, match="nobody"):
        plot_trajectories(traj, tmp_path / "bad.png", not_home=["nobody"])


def test_min_distance_with_all_nan_ab_and_no_rho(tmp_path):
    traj = _filled(3, 0, steps=50, nan_ab=True)
    assert np.isnan(traj.d_ab).all()
    _assert_png(plot_min_distance(traj, tmp_path / "md.png", d_m=0.8))
    _assert_png(plot_trajectories(traj, tmp_path / "tr.png"))


def test_plots_for_a_single_agent(tmp_path):
    traj = _filled(1, 0, steps=10, nan_ab=True)
    assert np.isnan(traj.d_aa).all() and np.isnan(traj.d_ab).all()
    _assert_png(plot_trajectories(traj, tmp_path / "tr.png", rho=0.4))
    _assert_png(plot_min_distance(traj, tmp_path / "md.png", d_m=0.8, rho=0.4))


def test_plots_without_samples(tmp_path):
    traj = _recorder(2, 1).finish()
    _assert_png(plot_trajectories(traj, tmp_path / "tr.png", rho=0.4))
    _assert_png(plot_min_distance(traj, tmp_path / "md.png", d_m=0.8))


def test_many_agents_long_series_decimated(tmp_path):
    n, steps = 60, 5000
    rng = np.random.default_rng(1)
    ids = [f"a{i:03d}" for i in range(n)]
    classes = ["A"] * (n - 5) + ["B"] * 5
    poses = np.cumsum(rng.normal(scale=0.01, size=(steps, n, 3)), axis=0)
    t = np.arange(steps) * 0.01
    d = 1.0 + 0.1 * np.sin(t)
    d[1234] = 0.123  # a single-step dip must survive decimation
    traj = Trajectory(
        ids=tuple(ids),
        classes=tuple(classes),
        goals=poses[-1],
        starts=poses[0],
        t=t,
        poses=poses,
        t_min=t,
        d_aa=d,
        d_ab=d + 0.2,
    )
    _assert_png(plot_trajectories(traj, tmp_path / "tr.png", rho=0.05))
    _assert_png(plot_min_distance(traj, tmp_path / "md.png", d_m=0.8, rho=0.05))
    tt, dd = _decimate_min_max(t, d)
    assert tt.shape[0] < steps and np.nanmin(dd) == 0.123 and np.all(np.diff(tt) >= 0)



def _box_inputs(b_far: bool):
    """Two class-A agents in [0, 4] x [0, 2] and one class-B driving 40 m (or 1 m)."""
    T = 11
    xy = np.zeros((T, 3, 2))
    xy[:, 0] = np.column_stack((np.linspace(0, 4, T), np.zeros(T)))
    xy[:, 1] = np.column_stack((np.linspace(4, 0, T), np.full(T, 2.0)))
    reach = 40.0 if b_far else 1.0
    xy[:, 2] = np.column_stack((np.linspace(2 - reach, 2 + reach, T), np.ones(T)))
    starts = xy[0]
    goals = np.array([[4.0, 0.0], [0.0, 2.0], [math.nan, math.nan]])
    is_a = np.array([True, True, False])
    return xy, starts, goals, xy[-1], is_a


def test_the_view_is_the_crowd_not_the_class_b_traffic_crossing_it():
    xy, starts, goals, final, is_a = _box_inputs(b_far=True)
    lo, hi = view_box(xy, starts, goals, final, is_a, np.empty((0, 3)), 0.4)
    # the class-A extent [0, 4] x [0, 2], padded by ρ and a margin of at least 0.5 m
    assert np.allclose(lo, [-0.9, -0.9]) and np.allclose(hi, [4.9, 2.9])
    # obstacles are part of the scene
    lo, hi = view_box(xy, starts, goals, final, is_a, np.array([[10.0, 1.0, 1.0]]), 0.4)
    assert hi[0] > 11.0
    # with no class-A agent the class-B paths set it
    lo, hi = view_box(xy, starts, goals, final, np.zeros(3, dtype=bool), np.empty((0, 3)), 0.0)
    assert lo[0] < -37.0 and hi[0] > 41.0


def test_class_b_paths_leaving_the_view_get_an_arrow_inside_it(tmp_path):
    from matplotlib.figure import Figure

    xy, starts, goals, final, is_a = _box_inputs(b_far=True)
    lo, hi = view_box(xy, starts, goals, final, is_a, np.empty((0, 3)), 0.4)
    xy_b = np.concatenate((xy[:, 2:], np.full((xy.shape[0], 1, 2), 1.5)), axis=1)  # + one parked
    ax = Figure().add_subplot()
    _class_b_arrows(ax, xy_b, lo, hi)
    (arrow,) = ax.texts  # the parked class-B has no direction: no arrow
    (x0, y0), (x1, y1) = arrow.xyann, arrow.xy
    # at the path's point nearest the middle of the view (x = 2), pointing along +x
    assert x0 < x1 == 2.0 and y0 == y1 == 1.0 and lo[0] <= x0
    # and the whole picture draws with the class-B clipped
    traj = _filled(3, 1, steps=100)
    poses = traj.poses.copy()
    poses[:, 3, 0] = np.linspace(-50.0, 50.0, poses.shape[0])
    traj = Trajectory(ids=traj.ids, classes=traj.classes, goals=traj.goals, starts=poses[0],
                      t=traj.t, poses=poses, t_min=traj.t_min, d_aa=traj.d_aa, d_ab=traj.d_ab)
    _assert_png(plot_trajectories(traj, tmp_path / "tr.png", rho=0.4))

def test_plot_argument_errors(tmp_path):
    traj = _filled(2, 0, steps=5)
    with pytest.raises(ValueError, match="obstacles"):
        plot_trajectories(traj, tmp_path / "x.png", obstacles=[(0.0, 0.0)])
    with pytest.raises(ValueError, match="d_m"):
        plot_min_distance(traj, tmp_path / "x.png", d_m=math.nan)
    assert not (tmp_path / "x.png").exists()

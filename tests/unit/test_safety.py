"""The safety record and its neighbour search, against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from world.safety import SafetyRecord, close_pairs


def brute(xs, ys, cutoff):
    out = {}
    for i in range(len(xs)):
        for j in range(i + 1, len(xs)):
            d = float(np.hypot(xs[i] - xs[j], ys[i] - ys[j]))
            if d < cutoff:
                out[(i, j)] = d
    return out


@pytest.mark.parametrize("n", [2, 10, 160, 161, 400, 900])
@pytest.mark.parametrize("layout", ["uniform", "line", "cluster"])
def test_close_pairs_matches_brute_force(n, layout):
    rng = np.random.default_rng(n)
    if layout == "uniform":
        xy = rng.uniform(-20, 20, (n, 2))
    elif layout == "line":  # every agent in one column: the worst case for an x-sweep
        xy = np.c_[rng.normal(0, 0.01, n), np.linspace(-30, 30, n)]
    else:
        xy = rng.normal(0, 2.0, (n, 2))
    I, J, D = close_pairs(xy[:, 0], xy[:, 1], 1.6)
    got = {(int(i), int(j)): float(d) for i, j, d in zip(I, J, D, strict=True)}
    assert set(got) == set(brute(xy[:, 0], xy[:, 1], 1.6))
    for k, d in brute(xy[:, 0], xy[:, 1], 1.6).items():
        assert got[k] == pytest.approx(d)
    assert (I < J).all()


def test_safety_record_counts_distinct_pairs_and_ignores_b_b():
    rec = SafetyRecord(["a", "b", "o1", "o2"], ["A", "A", "B", "B"], rho=0.4, d_m=0.8)
    poses = np.array([[0, 0, 0], [0.7, 0, 0], [5, 0, 0], [5.1, 0, 0]], dtype=float)
    rec.update(0.0, poses)
    rec.update(0.01, poses)
    s = rec.summary()
    assert s["violations"] == 1 and s["collisions"] == 1  # a–b once; o1–o2 not counted
    assert s["min_distance"]["AA"] == pytest.approx(0.7)
    poses[2] = [0.0, 0.85, 0.0]
    rec.update(0.02, poses)
    s = rec.summary()
    assert s["min_distance"]["AB"] == pytest.approx(0.85) and s["violations"] == 1
    assert rec.first_violation == 0.0


def test_obstacle_clearance_and_contact():
    rec = SafetyRecord(["a"], ["A"], rho=0.1, d_m=0.2, obstacles=[(1.0, 0.0, 0.3)])
    rec.update(0.0, np.array([[0.5, 0.0, 0.0]]))
    assert rec.summary()["min_distance"]["obstacle"] == pytest.approx(0.1)
    rec.update(0.1, np.array([[0.65, 0.0, 0.0]]))
    s = rec.summary()
    assert s["min_distance"]["obstacle"] == pytest.approx(-0.05) and s["collisions"] == 1


def _record_of(py_pairs, monkeypatch, n_a, n_b, seed):
    import world.safety

    monkeypatch.setattr(world.safety, "_PY_PAIRS", py_pairs)
    rng = np.random.default_rng(seed)
    n = n_a + n_b
    rec = SafetyRecord([f"x{k}" for k in range(n)], ["A"] * n_a + ["B"] * n_b, rho=0.4,
                       d_m=0.8, cutoff=1.6)
    xy = rng.uniform(-2.0, 2.0, (n, 2))
    lasts = []
    for step in range(40):
        xy += rng.normal(0.0, 0.08, (n, 2))
        poses = np.c_[xy, np.zeros(n)]
        I, J, D = rec.update(0.01 * step, poses)
        lasts.append((rec.last_d_aa, rec.last_d_ab, I.tolist(), J.tolist(), D.tolist()))
    return rec, lasts


@pytest.mark.parametrize("n_a,n_b", [(6, 0), (5, 3), (1, 4), (8, 8)])
def test_the_pair_by_pair_path_gives_the_masked_paths_figures(n_a, n_b, monkeypatch):
    """With few close pairs SafetyRecord.update works pair by pair (fewer numpy
    calls); both ways must give the same figures to the bit: each step's smallest
    A–A and A–B distances (NaN for none), the per-agent minima, and every violating
    and colliding pair with the time it first did."""
    few, few_lasts = _record_of(10**6, monkeypatch, n_a, n_b, n_a * 10 + n_b)
    masked, masked_lasts = _record_of(0, monkeypatch, n_a, n_b, n_a * 10 + n_b)
    assert np.array_equal(few.per_agent_min, masked.per_agent_min)
    assert few.summary() == masked.summary()
    assert few.violation_pairs == masked.violation_pairs and few.violation_pairs
    assert few.collision_pairs == masked.collision_pairs
    assert (few.first_violation, few.first_collision) == (masked.first_violation,
                                                          masked.first_collision)
    assert np.array_equal(np.array(few_lasts, dtype=object)[:, :2].astype(float),
                          np.array(masked_lasts, dtype=object)[:, :2].astype(float),
                          equal_nan=True)
    assert [x[2:] for x in few_lasts] == [x[2:] for x in masked_lasts]


def _stopped_record():
    rec = SafetyRecord(["a0", "a1", "a2", "b0"], ["A", "A", "A", "B"], rho=0.4, d_m=0.8)
    rec.set_avoiding(0, False)  # a0's process was killed: it avoids no one
    return rec


def test_a_stopped_robot_and_a_class_b_are_a_pair_that_is_not_counted_but_kept():
    rec = _stopped_record()
    poses = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [0.5, 0, 0]], dtype=float)
    rec.update(1.0, poses)
    s = rec.summary()
    assert s["collisions"] == 0 and s["violations"] == 0
    assert s["min_distance"]["AB"] is None and rec.min_ab == np.inf
    assert rec.per_agent_min[0] == np.inf  # nor in a0's own figure
    un = rec.uncounted_summary()
    assert un == {"min_distance": 0.5, "collisions": 1, "violations": 1,
                  "collision_pairs": ["a0-b0"], "violation_pairs": ["a0-b0"]}
    assert rec.uncounted_collisions == {("a0", "b0"): 1.0}
    # a running class-A near the dead robot must avoid it: that pair is counted
    poses[1] = [0.0, 0.7, 0.0]
    rec.update(2.0, poses)
    s = rec.summary()
    assert s["violations"] == 1 and ("a0", "a1") in rec.violation_pairs
    assert s["min_distance"]["AA"] == pytest.approx(0.7)
    # ... and so is a1 with the class-B
    assert s["min_distance"]["AB"] == pytest.approx(float(np.hypot(0.5, 0.7)))


def test_a_robot_that_avoids_again_is_counted_again():
    rec = _stopped_record()
    poses = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [0.7, 0, 0]], dtype=float)
    rec.update(1.0, poses)
    rec.set_avoiding(0, True)  # resumed or restarted
    rec.update(2.0, poses)
    assert rec.violation_pairs == {("a0", "b0"): 2.0}
    assert rec.uncounted_violations == {("a0", "b0"): 1.0}
    assert rec.summary()["min_distance"]["AB"] == pytest.approx(0.7)


def test_two_stopped_robots_are_not_counted_and_a_class_b_never_avoids():
    rec = _stopped_record()
    rec.set_avoiding(1, False)
    poses = np.array([[0, 0, 0], [0.6, 0, 0], [20, 0, 0], [30, 0, 0]], dtype=float)
    rec.update(1.0, poses)
    assert rec.summary()["violations"] == 0
    assert rec.uncounted_summary()["violation_pairs"] == ["a0-a1"]
    with pytest.raises(ValueError, match="b0 is class-B"):
        rec.set_avoiding(3, True)


def test_far_apart_the_smallest_distances_leave_the_stopped_pairs_out():
    rec = _stopped_record()
    poses = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [3, 0, 0]], dtype=float)
    rec.update(1.0, poses)  # no pair within the cutoff (1.6 m)
    rec.observe_far(poses)
    # a0–b0 (3 m) is left out; a1–b0 (7 m) is the nearest counted A–B pair
    assert rec.min_ab == pytest.approx(7.0)
    assert rec.min_aa == pytest.approx(10.0)  # a0–a1 is still counted


@pytest.mark.parametrize("n_a,n_b", [(5, 3), (8, 8)])
def test_both_paths_leave_the_same_stopped_pairs_out(n_a, n_b, monkeypatch):
    """The pair-by-pair path and the masked one, with two robots stopped."""
    import world.safety

    recs = []
    for py_pairs in (10**6, 0):
        monkeypatch.setattr(world.safety, "_PY_PAIRS", py_pairs)
        rng = np.random.default_rng(n_a * 10 + n_b)
        n = n_a + n_b
        rec = SafetyRecord([f"x{k}" for k in range(n)], ["A"] * n_a + ["B"] * n_b, rho=0.4,
                           d_m=0.8, cutoff=1.6)
        rec.set_avoiding(0, False)
        rec.set_avoiding(1, False)
        xy = rng.uniform(-2.0, 2.0, (n, 2))
        for step in range(40):
            xy += rng.normal(0.0, 0.08, (n, 2))
            rec.update(0.01 * step, np.c_[xy, np.zeros(n)])
        recs.append(rec)
    few, masked = recs
    assert few.summary() == masked.summary()
    assert few.uncounted_summary() == masked.uncounted_summary()
    assert few.uncounted_violations == masked.uncounted_violations
    assert few.uncounted_violations  # the test sees some
    assert np.array_equal(few.per_agent_min, masked.per_agent_min)

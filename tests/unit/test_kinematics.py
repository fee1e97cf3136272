"""The world's unicycle integration: exact arcs, and the same bits on every CPU."""

from __future__ import annotations

import math

import numpy as np
import pytest

from world.kinematics import unicycle_step


def test_a_straight_step_moves_along_the_heading():
    p = np.array([[1.0, 2.0, 0.3]])
    got = unicycle_step(p, np.array([[0.5, 0.0]]), 0.1)
    assert got[0] == pytest.approx([1.0 + 0.05 * math.cos(0.3), 2.0 + 0.05 * math.sin(0.3), 0.3])


def test_a_turning_step_lands_on_the_exact_arc():
    # u = 1 m/s, ω = 1 rad/s for π/2 s from the origin heading east: a quarter circle
    # of radius 1 m, ending at (1, 1) heading north
    got = unicycle_step(np.zeros((1, 3)), np.array([[1.0, 1.0]]), math.pi / 2)
    assert got[0] == pytest.approx([1.0, 1.0, math.pi / 2], abs=1e-12)


def test_two_half_steps_are_one_step():
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-math.pi, math.pi, 50)])
    c = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-10, 10, 50)])
    once = unicycle_step(p, c, 0.02)
    twice = unicycle_step(unicycle_step(p, c, 0.01), c, 0.01)
    assert np.abs(once[:, :2] - twice[:, :2]).max() < 1e-12
    assert np.abs(np.angle(np.exp(1j * (once[:, 2] - twice[:, 2])))).max() < 1e-12


def test_the_heading_stays_within_minus_pi_and_pi():
    got = unicycle_step(np.array([[0.0, 0.0, 3.1]]), np.array([[0.0, 10.0]]), 0.1)
    assert -math.pi <= got[0, 2] <= math.pi
    assert got[0, 2] == pytest.approx(3.1 + 1.0 - 2 * math.pi)


@pytest.mark.parametrize("py_rows", [1000, 0], ids=["python", "numpy"])
def test_the_step_is_the_c_librarys_arithmetic_to_the_last_bit(py_rows, monkeypatch):
    """Runs are the same on every machine only if no numpy transcendental is in the
    step: numpy's AVX-512 sin and cos differ from the C library's in the last bit
    (world/kinematics.py), and a crowd turns one bit into another run. The small
    fleet's row loop and the large one's arrays give the same bits, standing bodies
    (u = 0, the row loop's shortcut) and signed zeros among them."""
    import world.kinematics

    monkeypatch.setattr(world.kinematics, "_PY_ROWS", py_rows)
    rng = np.random.default_rng(9)
    p = np.column_stack([rng.uniform(-5, 5, (200, 2)), rng.uniform(-math.pi, math.pi, 200)])
    c = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-10, 10, 200)])
    c[:20, 1] = 0.0
    c[20:60, 0] = 0.0  # standing, turning or not
    c[40:50, 1] = 0.0
    c[60, 0] = -0.0
    p[20:26, 0] = [0.0, -0.0, 0.0, -0.0, 1.0, -1.0]
    p[20:26, 1] = [-0.0, 0.0, 2.0, -2.0, 0.0, -0.0]
    p[24:26, 2] = [0.5, -2.5]  # cos < 0 at -2.5: x + (−0) must keep its sign
    dt = 0.01
    want = []
    for (x, y, th), (u, w) in zip(p.tolist(), c.tolist(), strict=True):
        half = 0.5 * w * dt
        f = 1.0 if abs(w * dt) < 1e-9 else math.sin(half) / half
        want.append([x + u * dt * f * math.cos(th + half), y + u * dt * f * math.sin(th + half),
                     math.atan2(math.sin(th + w * dt), math.cos(th + w * dt))])
    got = unicycle_step(p, c, dt)
    assert got.tolist() == want
    assert [math.copysign(1.0, v) for v in got[20:26, :2].ravel()] == [
        math.copysign(1.0, v) for row in want[20:26] for v in row[:2]]
    # a non-contiguous out is filled as well
    wide = np.zeros((200, 6))
    assert unicycle_step(p, c, dt, out=wide[:, ::2]).tolist() == want
    assert wide[:, 1::2].tolist() == np.zeros((200, 3)).tolist()


def test_out_is_filled_and_an_empty_fleet_is_fine():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    out = np.empty_like(p)
    res = unicycle_step(p, np.array([[1.0, 0.0], [0.0, 0.0]]), 0.5, out=out)
    assert res is out and out.tolist() == [[0.5, 0.0, 0.0], [1.0, 1.0, 1.0]]
    assert unicycle_step(np.zeros((0, 3)), np.zeros((0, 2)), 0.1).shape == (0, 3)


@pytest.mark.parametrize("py_upto", [64, 0], ids=["python", "numpy"])
def test_the_simulators_batch_of_commands_obeys_the_single_command_rule(py_upto, monkeypatch):
    """WorldCore.set_controls (the simulator's path, in Python for a small fleet and
    in numpy for a large one) and set_control (the world process's) clip to the
    actuator limits and stop a robot whose command is not finite, the same way."""
    import world.core
    from protocol.scenario import load_scenario
    from world.core import WorldCore

    monkeypatch.setattr(world.core, "_PY_CONTROLS", py_upto)

    sc = load_scenario("circle")
    one, many = WorldCore(sc), WorldCore(sc)
    cmds = [(0.3, 0.5), (2.0, -20.0), (-5.0, 20.0), (math.nan, 1.0), (0.4, math.inf),
            (-math.inf, 0.0), (-0.2, -0.1), (1.0, 10.0)]
    idx = list(range(len(cmds)))
    for k, (u, w) in zip(idx, cmds, strict=True):
        one.set_control(k, u, w)
    many.set_controls(idx, [u for u, _ in cmds], [w for _, w in cmds])
    assert np.array_equal(one.controls, many.controls)
    # a subset of the agents (some are down): only their rows change
    part = WorldCore(sc)
    part.set_controls([1, 3], [0.1, 0.2], [0.3, 0.4])
    assert part.controls[[1, 3]].tolist() == [[0.1, 0.3], [0.2, 0.4]]
    assert not part.controls[[0, 2, 4, 5, 6, 7]].any()
    # indices as an array, all of them or some
    arr = WorldCore(sc)
    arr.set_controls(np.arange(8), [0.1] * 8, [0.2] * 8)
    arr.set_controls(np.array([2]), [0.3], [0.4])
    assert arr.controls.tolist() == [[0.1, 0.2]] * 2 + [[0.3, 0.4]] + [[0.1, 0.2]] * 5
    with pytest.raises(ValueError, match="8 agents but 1 u"):
        many.set_controls(idx, [0.1], [0.2] * 8)  # numpy would spread it over all
    p = sc.params
    assert many.controls.tolist() == [[0.3, 0.5], [p.u_max, -p.omega_max],
                                      [-p.u_max, p.omega_max], [0.0, 0.0], [0.0, 0.0],
                                      [0.0, 0.0], [-0.2, -0.1], [1.0, 10.0]]


def test_both_paths_agree_on_bad_values_too(monkeypatch):
    """Not finite is not the world's (set_controls stops such a robot), but a direct
    caller gets the same from the row loop's standing shortcut as from numpy: NaN
    for a NaN heading or turn rate, math's ValueError for an infinite one."""
    import world.kinematics

    nan, inf = math.nan, math.inf
    p = np.array([[1.0, 2.0, nan], [1.0, 2.0, 0.3]])
    c = np.array([[0.0, 0.0], [0.0, nan]])
    got = {}
    for rows in (1000, 0):
        monkeypatch.setattr(world.kinematics, "_PY_ROWS", rows)
        got[rows] = unicycle_step(p, c, 0.01)
        for bad_p, bad_c in (([1.0, 2.0, inf], [0.0, 0.0]), ([1.0, 2.0, 0.3], [0.0, inf])):
            with pytest.raises(ValueError, match="math domain error"):
                unicycle_step(np.array([bad_p]), np.array([bad_c]), 0.01)
    assert np.array_equal(got[1000], got[0], equal_nan=True)
    assert np.isnan(got[0][:, :2]).all()

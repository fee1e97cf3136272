"""The plane choice (Robust.plane_gamma): the velocity nearest the nominal one that
meets every neighbour's bound as a half-plane, and what it does to decide and to a
delayed class-B crowd."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.decision import Goal, Memory, Neighbour, _plane_velocity, decide
from protocol.params import Params, Robust
from protocol.scenario import load_scenario
from tests.support.gen import perturbed_starts
from world.sim import simulate

P = Params()
GAMMA = 1.0


def _geo(nbrs, x=0.0, y=0.0):
    out = []
    for nb in nbrs:
        rx, ry = x - nb.x, y - nb.y
        out.append((rx, ry, math.hypot(rx, ry), math.hypot(rx, ry), nb.u * math.cos(nb.theta),
                    nb.u * math.sin(nb.theta), nb.is_b, nb.is_b))
    return out


def _half_planes(nbrs, only_b=False):
    """The same half-planes, written out from the docstring of _plane_velocity."""
    d_eps = P.d_r - P.epsilon
    planes = []
    for nb, (rx, ry, d, de, kvx, kvy, _h, is_b) in zip(nbrs, _geo(nbrs), strict=True):
        n = np.array([rx, ry]) / d
        if is_b:
            if de <= P.d_c:
                planes.append((n, nb.ubound - GAMMA * (de - P.d_m)))
        elif not only_b and de <= d_eps:
            w = max(0.0, (de - P.d_m) / (d_eps - P.d_m))
            s = 1.0 if nb.nc else P.epsilon_i
            planes.append((n, (1 - w) * s * (n @ [kvx, kvy]) - w * P.u_max))
    return planes


def _random_neighbours(rng):
    nbrs = []
    for k in range(int(rng.integers(1, 7))):
        bearing = rng.uniform(-math.pi, math.pi)
        d = rng.uniform(0.82, 1.2)
        x, y = d * math.cos(bearing), d * math.sin(bearing)
        th = rng.uniform(-math.pi, math.pi)
        if rng.random() < 0.4:
            nbrs.append(Neighbour(f"b{k}", x, y, th, 0.3, 0.0, True, False, False, 0.3))
        else:
            nbrs.append(Neighbour(f"a{k}", x, y, th, rng.uniform(-0.5, 0.5), 0.0, False, False,
                                  bool(rng.random() < 0.3), P.u_max))
    return nbrs


def test_the_plane_choice_is_the_nearest_velocity_meeting_every_half_plane():
    """Against a dense search of the disc |v| ≤ u_max, on 300 random neighbourhoods."""
    rng = np.random.default_rng(7)
    r = np.sqrt(np.linspace(0.0, 1.0, 90))[:, None] * P.u_max
    a = np.linspace(-math.pi, math.pi, 360, endpoint=False)[None, :]
    grid = np.stack(((r * np.cos(a)).ravel(), (r * np.sin(a)).ravel()), axis=1)
    found = none = 0
    for _ in range(300):
        nbrs = _random_neighbours(rng)
        vd = rng.uniform(-0.6, 0.6, 2)
        v = _plane_velocity(vd[0], vd[1], nbrs, _geo(nbrs), P, GAMMA, False)
        planes = _half_planes(nbrs)
        ok = np.ones(len(grid), dtype=bool)
        for n, b in planes:
            ok &= grid @ n >= b
        if v is None:
            none += 1
            assert not ok.any(), "a velocity meets every half-plane, but none was found"
            continue
        found += 1
        v = np.asarray(v)
        assert np.hypot(*v) <= P.u_max + 1e-9
        for n, b in planes:
            assert v @ n >= b - 1e-7
        if ok.any():
            best = np.min(np.hypot(*(grid[ok] - vd).T))
            assert np.hypot(*(v - vd)) <= best + 1e-9
    assert found > 100 and none > 10  # both outcomes are exercised


def test_a_nominal_velocity_that_meets_every_half_plane_is_kept():
    behind = Neighbour("o", -1.1, 0.0, 0.0, 0.3, 0.0, True, False, False, 0.3)  # 1.1 m behind
    v = _plane_velocity(0.5, 0.0, [behind], _geo([behind]), P, GAMMA, False)
    # n·v = 0.5 ≥ 0.3 − 1 × (1.1 − 0.8): kept as it is
    assert v == (0.5, 0.0)


def test_with_no_velocity_for_all_the_class_b_half_planes_still_count():
    # a class-B on each side, 0.85 m away: the barrier asks 0.25 m/s away from both
    left = Neighbour("o1", -0.85, 0.0, 0.0, 0.3, 0.0, True, False, False, 0.3)
    right = Neighbour("o2", 0.85, 0.0, math.pi, 0.3, 0.0, True, False, False, 0.3)
    nbrs = [left, right]
    assert _plane_velocity(0.0, 0.5, nbrs, _geo(nbrs), P, GAMMA, False) is None
    # a class-B behind (v_x ≥ 0.2) and a busy class-A ahead on the left coming closer
    # (v_x + v_y ≤ 0.094): they fit only by leaving to the right
    s = 0.6 / math.hypot(0.6, 0.6)
    a = Neighbour("k", 0.6, 0.6, -0.75 * math.pi, 0.4, 0.0, False, False, True, P.u_max)
    b = Neighbour("o", -0.9, 0.0, 0.0, 0.3, 0.0, True, False, False, 0.3)
    v = _plane_velocity(0.5, 0.0, [a, b], _geo([a, b]), P, GAMMA, False)
    assert v is not None and v[0] >= 0.2 - 1e-9 and v[1] < -0.1
    assert -s * v[0] - s * v[1] >= -0.067 - 1e-3
    v_b = _plane_velocity(0.5, 0.0, [a, b], _geo([a, b]), P, GAMMA, True)
    assert v_b == (0.5, 0.0)  # the class-B alone: straight on is away from it


def test_decide_uses_the_plane_choice_only_when_switched_on():
    # heading straight at a class-B 0.9 m ahead, itself coming head-on
    b = Neighbour("o", 0.9, 0.0, math.pi, 0.3, 0.0, True, False, False, 0.3)
    goal = Goal.make(10.0, 0.0, 0.0)
    off = decide(0.0, 0.0, 0.0, goal, [b], P, Robust(inflate=False), m_off := Memory())
    on = decide(0.0, 0.0, 0.0, goal, [b], P, Robust(inflate=False, plane_gamma=GAMMA),
                m_on := Memory())
    assert m_off.n_plane == 0 and m_on.n_plane == 1
    # Both point the field away (φ = π). Off, the paper's (23b) backs off at the
    # least speed its bound allows; on, the nominal velocity straight away, 0.5 m/s,
    # meets the barrier (0.3 − 1 × 0.1 m/s) and is kept.
    assert off.phi == on.phi == pytest.approx(math.pi)
    assert off.u == pytest.approx(-0.175, abs=1e-6)
    assert on.u == pytest.approx(-0.5 * math.tanh(10.0), abs=1e-6)


@pytest.mark.slow
def test_a_delayed_class_b_crowd_that_breaks_d_m_is_clean_with_the_plane_choice():
    """paper-20-classB with its starts perturbed (variant 193) on 0.2 s delay, 0.05 s
    jitter and 30 % loss: by default a class-A agent comes closer than d_m to a
    class-B; with the plane choice nobody does (docs/reliability.md §3)."""
    ch = ["channel.delay=0.2", "channel.jitter=0.05", "channel.loss=0.3"]
    off = simulate(perturbed_starts(load_scenario("paper-20-classB", ch), 193)).summary
    on = simulate(perturbed_starts(load_scenario("paper-20-classB",
                                                 [*ch, "robust.plane_gamma=1.0"]), 193)).summary
    assert off["violations"] > 0
    assert on["violations"] == 0 and on["collisions"] == 0
    assert on["converged"] == on["agents"]["A"]

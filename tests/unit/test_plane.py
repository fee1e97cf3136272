"""The plane choice (Robust.plane_gamma, plane_age): the velocity nearest the nominal
one that meets every neighbour's bound as a half-plane, when decide uses it, and what
it does to a delayed class-B crowd."""

from __future__ import annotations

import math

import numpy as np
import pytest

import protocol.decision as dec
from protocol.decision import Goal, Memory, Neighbour, _nearest_velocity, _plane_velocity, decide
from protocol.params import Params, Robust
from protocol.scenario import load_scenario
from tests.support.gen import perturbed_starts
from world.sim import simulate

P = Params()
GAMMA = 1.0


def _geo(nbrs, x=0.0, y=0.0):
    """decide's per-neighbour tuple (no inflation)."""
    out = []
    for nb in nbrs:
        rx, ry = x - nb.x, y - nb.y
        out.append((rx, ry, math.hypot(rx, ry), math.hypot(rx, ry), nb.u * math.cos(nb.theta),
                    nb.u * math.sin(nb.theta), nb.is_b, nb.is_b,
                    nb.ubound if nb.is_b else (1.0 if nb.nc else P.epsilon_i)))
    return out


def _half_planes(nbrs, only_b=False):
    """The same half-planes, written out from the docstring of _plane_velocity."""
    d_eps = P.d_r - P.epsilon
    planes = []
    for nb, (rx, ry, d, de, kvx, kvy, _h, is_b, _s) in zip(nbrs, _geo(nbrs), strict=True):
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
    """Against a dense search of the disc |v| ≤ u_max, on 600 random neighbourhoods:
    the nearest velocity meeting every half-plane; where none does, the nearest
    meeting the class-B ones; None only where not even those can be met."""
    rng = np.random.default_rng(11)
    r = np.sqrt(np.linspace(0.0, 1.0, 90))[:, None] * P.u_max
    a = np.linspace(-math.pi, math.pi, 360, endpoint=False)[None, :]
    grid = np.stack(((r * np.cos(a)).ravel(), (r * np.sin(a)).ravel()), axis=1)
    outcomes = {"all": 0, "class-B": 0, "none": 0}
    for _ in range(600):
        nbrs = _random_neighbours(rng)
        vd = rng.uniform(-0.6, 0.6, 2)
        v = _plane_velocity(vd[0], vd[1], _geo(nbrs), P, GAMMA)
        ok = {}
        for key, only_b in (("all", False), ("class-B", True)):
            ok[key] = np.ones(len(grid), dtype=bool)
            for n, b in _half_planes(nbrs, only_b):
                ok[key] &= grid @ n >= b
        key = "all" if ok["all"].any() else ("class-B" if ok["class-B"].any() else "none")
        outcomes[key] += 1
        if v is None:
            assert key == "none", f"a velocity meets the {key} half-planes, but none was found"
            continue
        v = np.asarray(v)
        assert np.hypot(*v) <= P.u_max + 1e-9
        planes = _half_planes(nbrs, key == "class-B")
        for n, b in planes:
            assert v @ n >= b - 1e-7
        if key != "none":
            best = np.min(np.hypot(*(grid[ok[key]] - vd).T))
            assert np.hypot(*(v - vd)) <= best + 1e-9
    assert min(outcomes.values()) >= 5, outcomes  # every outcome is exercised


def test_a_nominal_velocity_that_meets_every_half_plane_is_kept():
    behind = Neighbour("o", -1.1, 0.0, 0.0, 0.3, 0.0, True, False, False, 0.3)  # 1.1 m behind
    v = _plane_velocity(0.5, 0.0, _geo([behind]), P, GAMMA)
    # n·v = 0.5 ≥ 0.3 − 1 × (1.1 − 0.8): kept as it is
    assert v == (0.5, 0.0)


def test_with_no_velocity_for_all_the_class_b_half_planes_still_count():
    # a class-B on each side, 0.85 m away: the barrier asks 0.25 m/s away from both
    left = Neighbour("o1", -0.85, 0.0, 0.0, 0.3, 0.0, True, False, False, 0.3)
    right = Neighbour("o2", 0.85, 0.0, math.pi, 0.3, 0.0, True, False, False, 0.3)
    assert _plane_velocity(0.0, 0.5, _geo([left, right]), P, GAMMA) is None
    # a class-B behind (v_x ≥ 0.2) and a busy class-A ahead on the left coming closer
    # (v_x + v_y ≤ 0.094): they fit only by leaving to the right
    s = 0.6 / math.hypot(0.6, 0.6)
    a = Neighbour("k", 0.6, 0.6, -0.75 * math.pi, 0.4, 0.0, False, False, True, P.u_max)
    b = Neighbour("o", -0.9, 0.0, 0.0, 0.3, 0.0, True, False, False, 0.3)
    v = _plane_velocity(0.5, 0.0, _geo([a, b]), P, GAMMA)
    assert v is not None and v[0] >= 0.2 - 1e-9 and v[1] < -0.1
    assert -s * v[0] - s * v[1] >= -0.067 - 1e-3
    # the class-B's alone: straight on is away from it
    assert _nearest_velocity(0.5, 0.0, [(1.0, 0.0, 0.3 - GAMMA * 0.1)], P.u_max) == (0.5, 0.0)
    # and where the class-A's cannot be met with it, the class-B's alone are
    pinned = Neighbour("k", 0.85, 0.0, math.pi, 0.5, 0.0, False, False, True, P.u_max)
    v = _plane_velocity(0.5, 0.0, _geo([pinned, b]), P, GAMMA)  # B behind, A head-on
    assert v is not None and v[0] >= 0.3 - 0.1 - 1e-9


def _head_on(age):
    """Heading straight at a class-B 0.9 m ahead, itself coming head-on, with a class-A
    1.22 m away (within R_c, beyond d_c) whose information is ``age`` s old."""
    b = Neighbour("o", 0.9, 0.0, math.pi, 0.3, 0.0, True, False, False, 0.3)
    a = Neighbour("k", -0.3, 1.1832, 0.0, 0.0, age, False, False, False, P.u_max)
    return [b, a]


def test_decide_uses_the_plane_choice_once_information_is_stale():
    goal = Goal.make(10.0, 0.0, 0.0)
    runs = {}
    for key, robust, age in (("fresh", Robust(inflate=False), 0.05),
                             ("stale", Robust(inflate=False), 0.2),
                             ("off", Robust(inflate=False, plane_gamma=0.0), 0.2),
                             ("always", Robust(inflate=False, plane_age=0.0), 0.05)):
        m = Memory()
        runs[key] = (decide(0.0, 0.0, 0.0, goal, _head_on(age), P, robust, m), m)
    assert {k: m.n_plane for k, (_d, m) in runs.items()} == {
        "fresh": 0, "stale": 1, "off": 0, "always": 1}
    # The field points away (φ = π). Without the plane choice the paper's (23b) backs
    # off at the least speed its bound allows; with it, the nominal velocity straight
    # away, 0.5 m/s, meets the barrier (0.3 − 1 × 0.1 m/s) and is kept, and as the
    # agent is already backing off it goes on facing the class-B (φ = 0), reversing.
    for key in ("fresh", "off"):
        d = runs[key][0]
        assert d.phi == pytest.approx(math.pi, abs=0.05), key
        assert d.u == pytest.approx(-0.175, abs=1e-6), key
    for key in ("stale", "always"):
        d = runs[key][0]
        assert d.phi == pytest.approx(0.0, abs=1e-9), key
        assert d.u == pytest.approx(-0.5 * math.tanh(10.0), abs=1e-6), key


def test_the_plane_choice_is_latched_until_no_class_b_is_in_view():
    goal = Goal.make(10.0, 0.0, 0.0)
    m = Memory()
    robust = Robust(inflate=False)
    decide(0.0, 0.0, 0.0, goal, _head_on(0.2), P, robust, m)
    assert m.stale and m.n_plane == 1
    decide(0.0, 0.0, 0.0, goal, _head_on(0.05), P, robust, m)  # fresh again: still on
    assert m.stale and m.n_plane == 2
    decide(0.0, 0.0, 0.0, goal, _head_on(0.05)[1:], P, robust, m)  # the class-B is gone
    assert not m.stale
    decide(0.0, 0.0, 0.0, goal, _head_on(0.05), P, robust, m)  # back, with fresh news
    assert not m.stale and m.n_plane == 2


def test_decide_hands_the_solver_the_half_planes_of_its_docstring(monkeypatch):
    """The half-planes decide builds from its own per-neighbour tuple are those written
    out independently above (on random in-band neighbourhoods, no inflation)."""
    seen = []
    orig = dec._nearest_velocity

    def spy(vdx, vdy, cons, u_max):
        seen.append(list(cons))
        return orig(vdx, vdy, cons, u_max)

    monkeypatch.setattr(dec, "_nearest_velocity", spy)
    rng = np.random.default_rng(3)
    goal = Goal.make(10.0, 0.0, 0.0)
    checked = 0
    for _ in range(100):
        nbrs = _random_neighbours(rng)
        seen.clear()
        decide(0.0, 0.0, float(rng.uniform(-math.pi, math.pi)), goal, nbrs, P,
               Robust(inflate=False, plane_age=0.0), Memory())
        if not seen:
            continue  # no class-B bound, or the field cancelled
        want = np.array(sorted((n[0], n[1], b) for n, b in _half_planes(nbrs)))
        got = np.array(sorted(seen[0]))
        assert got.shape == want.shape and np.allclose(got, want, atol=1e-12)
        checked += 1
    assert checked > 30


@pytest.mark.slow
@pytest.mark.parametrize("variant", [6, 21])
def test_a_delayed_class_b_crowd_that_breaks_d_m_is_clean_with_the_plane_choice(variant):
    """paper-20-classB with its starts perturbed on 0.2 s delay, 0.05 s jitter and 30 %
    loss: without the plane choice a class-A agent comes closer than d_m to a class-B;
    with it nobody does (docs/reliability.md §3). The guard is off for both, and the
    escape is the opening-rate one of then; the defaults are clean. (Of variants 0-47
    on this channel, 11 violate with both off, all of them clean with the plane choice
    alone and with the defaults; these are two of them. Re-chosen twice on 2026-12-19,
    when the silent bound's margin went to 0 and when a body not heard yet stopped
    being counted on, both of which change runs with late or lost messages; the
    standing cap of 2026-12-24 (build_neighbours) changed which ones (10 before). Variant
    162, chosen before runs were the same on every CPU, violated on one machine only:
    world/kinematics.py.)"""
    ch = ["channel.delay=0.2", "channel.jitter=0.05", "channel.loss=0.3"]

    def run(*extra):
        return simulate(perturbed_starts(load_scenario("paper-20-classB", [*ch, *extra]),
                                         variant)).summary
    # with the opening-rate escape of then: the planned escape alone clears variant 6
    old = "robust.escape_horizon=0"
    off = run("robust.plane_gamma=0", "robust.guard_horizon=0", old)
    alone = run("robust.guard_horizon=0", old)
    assert off["violations"] > 0
    for on in (alone, run()):
        assert on["violations"] == 0 and on["collisions"] == 0
        assert on["converged"] == on["agents"]["A"]

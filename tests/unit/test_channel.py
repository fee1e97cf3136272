"""The link model: determinism, delay/jitter, Bernoulli and Gilbert–Elliott loss,
range, partitions, degrade overrides, and the delay line."""

from __future__ import annotations

import itertools
import math
import zlib
from types import SimpleNamespace

import numpy as np
import pytest

from world.channel import DelayLine, LinkConfig, LinkModel, stable_hash


def run(model: LinkModel, sender: str, receiver: str, n: int, dt: float = 0.05,
        distance: float = 0.5) -> list[float | None]:
    return [model.decide(sender, receiver, k * dt, distance) for k in range(n)]


NOISY = LinkConfig(delay=0.02, jitter=0.03, loss=0.2, burst=(0.05, 0.3, 0.8, 0.01), range=1.25)


# ------------------------------------------------------------------ config


def test_from_channel_duck_typed():
    ch = SimpleNamespace(delay=0.1, jitter=0.02, loss=0.05, range=None,
                         burst=SimpleNamespace(p_good_bad=0.02, p_bad_good=0.3, loss_bad=1.0,
                                               loss_good=0.0))
    c = LinkConfig.from_channel(ch, default_range=1.25)
    assert c == LinkConfig(0.1, 0.02, 0.05, (0.02, 0.3, 1.0, 0.0), 1.25)
    # A [channel] table as a mapping; loss_good defaults to 0; explicit range wins.
    c = LinkConfig.from_channel({"delay": 0, "jitter": 0, "loss": 0, "range": 3.0,
                                 "burst": {"p_good_bad": 0.1, "p_bad_good": 0.5,
                                           "loss_bad": 0.9}}, 1.25)
    assert c.burst == (0.1, 0.5, 0.9, 0.0) and c.range == 3.0
    c = LinkConfig.from_channel(SimpleNamespace(delay=0.0, jitter=0.0, loss=0.0, burst=None), 2.0)
    assert c.range == 2.0 and c.burst is None and not c.stochastic


@pytest.mark.parametrize("kw", [dict(delay=-1), dict(jitter=-0.1), dict(loss=1.5), dict(loss=-0.1),
                                dict(loss=math.nan), dict(range=0), dict(delay=math.inf),
                                dict(burst=(0.1, 0.2, 1.5, 0.0)), dict(burst=(0.1, 0.2)),
                                dict(delay=True)])
def test_config_validation(kw):
    with pytest.raises(ValueError):
        LinkConfig(**kw)


def test_worse():
    a = LinkConfig(delay=0.1, jitter=0.0, loss=0.3, burst=None, range=2.0)
    b = LinkConfig(delay=0.0, jitter=0.05, loss=0.1, burst=(0.1, 0.5, 0.7, 0.0), range=1.0)
    w = a.worse(b)
    assert w == LinkConfig(0.1, 0.05, 0.3, (0.1, 0.5, 0.7, 0.0), 1.0) == b.worse(a)
    c = LinkConfig(burst=(0.2, 0.2, 0.5, 0.1))
    assert b.worse(c).burst == (0.2, 0.2, 0.7, 0.1)


def test_stable_hash_is_crc32():
    assert stable_hash("a01") == zlib.crc32(b"a01")  # not hash(): salted per process
    assert stable_hash("a01") == stable_hash("a01") != stable_hash("a02")


# ------------------------------------------------------------------ determinism


def test_same_seed_same_decisions():
    a, b = LinkModel(NOISY, seed=7), LinkModel(NOISY, seed=7)
    assert run(a, "a01", "a02", 3000) == run(b, "a01", "a02", 3000)
    assert a.counters() == b.counters()


def test_different_seed_or_link_differs():
    base = run(LinkModel(NOISY, seed=7), "a01", "a02", 500)
    assert base != run(LinkModel(NOISY, seed=8), "a01", "a02", 500)
    assert base != run(LinkModel(NOISY, seed=7), "a02", "a01", 500)  # directed links


def test_independent_of_link_first_use_order():
    links = [("a01", "a02"), ("a02", "a01"), ("a01", "b7"), ("x", "y")]
    n = 400
    # Model 1: links used one after the other; model 2: interleaved, in reverse order.
    m1 = LinkModel(NOISY, seed=3)
    seq1 = {ln: run(m1, *ln, n) for ln in links}
    m2 = LinkModel(NOISY, seed=3)
    seq2 = {ln: [] for ln in links}
    for k in range(n):
        for ln in reversed(links):
            seq2[ln].append(m2.decide(*ln, k * 0.05, 0.5))
    assert seq1 == seq2


def test_deterministic_link_never_touches_rng():
    m = LinkModel(LinkConfig(delay=0.1, range=1.25), seed=1)
    assert run(m, "a", "b", 100) == [pytest.approx(k * 0.05 + 0.1) for k in range(100)]
    assert m._links == {}


def test_loss_sweep_is_monotone_for_one_seed():
    # Common random numbers: raising loss only adds drops, and jitter values do not move.
    lo = run(LinkModel(LinkConfig(jitter=0.01, loss=0.1), 5), "a", "b", 5000)
    hi = run(LinkModel(LinkConfig(jitter=0.01, loss=0.3), 5), "a", "b", 5000)
    assert all(h is None or h == l for l, h in zip(lo, hi, strict=True))
    assert sum(h is None for h in hi) > sum(l is None for l in lo)


# ------------------------------------------------------------------ delay and jitter


def test_delay_and_jitter_bounds():
    cfg = LinkConfig(delay=0.05, jitter=0.02)
    m = LinkModel(cfg, seed=11)
    ts = [k * 0.01 for k in range(20_000)]
    lat = np.array([m.decide("a", "b", t, 0.0) - t for t in ts])
    assert lat.min() >= 0.05 and lat.max() < 0.07
    assert lat.mean() == pytest.approx(0.06, abs=5e-4)  # U(0, jitter) has mean jitter/2
    assert lat.std() == pytest.approx(0.02 / math.sqrt(12), rel=0.05)
    assert m.delivered == m.sent == 20_000


def test_jitter_may_reorder():
    m = LinkModel(LinkConfig(jitter=0.2), seed=2)
    at = run(m, "a", "b", 200, dt=0.01)
    assert any(b < a for a, b in itertools.pairwise(at))


# ------------------------------------------------------------------ loss


@pytest.mark.parametrize("p", [0.0, 0.05, 0.3, 1.0])
def test_bernoulli_loss_rate(p):
    n = 20_000
    m = LinkModel(LinkConfig(loss=p), seed=13)
    lost = sum(x is None for x in run(m, "a", "b", n))
    sigma = math.sqrt(n * p * (1 - p))
    assert abs(lost - n * p) <= 4 * sigma + 1e-9
    assert m.dropped_loss == m.dropped == lost and m.delivered == n - lost


def loss_runs(decisions: list[float | None]) -> list[int]:
    runs, cur = [], 0
    for d in decisions:
        if d is None:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    return runs


@pytest.mark.parametrize("p_gb,p_bg,loss_bad,loss_good", [
    (0.02, 0.3, 1.0, 0.0),
    (0.05, 0.2, 0.8, 0.02),
])
def test_gilbert_elliott_mean_loss(p_gb, p_bg, loss_bad, loss_good):
    n = 100_000
    m = LinkModel(LinkConfig(burst=(p_gb, p_bg, loss_bad, loss_good)), seed=17)
    lost = sum(x is None for x in run(m, "a", "b", n))
    pi_b = p_gb / (p_gb + p_bg)
    expected = pi_b * loss_bad + (1 - pi_b) * loss_good
    assert lost / n == pytest.approx(expected, abs=0.1 * expected)


def test_gilbert_elliott_burst_length():
    # loss_bad = 1, loss_good = 0: a loss run is one stay in the bad state, geometric.
    n, p_bg = 100_000, 0.3
    m = LinkModel(LinkConfig(burst=(0.02, p_bg, 1.0, 0.0)), seed=19)
    runs = loss_runs(run(m, "a", "b", n))
    assert len(runs) > 300
    assert np.mean(runs) == pytest.approx(1 / p_bg, rel=0.1)
    # Much burstier than Bernoulli at the same mean loss.
    bern = loss_runs(run(LinkModel(LinkConfig(loss=0.0625), 19), "a", "b", n))
    assert np.mean(bern) < 1.2 < np.mean(runs)


def test_bernoulli_and_burst_compose():
    n = 50_000
    m = LinkModel(LinkConfig(loss=0.2, burst=(0.02, 0.3, 1.0, 0.0)), seed=23)
    lost = sum(x is None for x in run(m, "a", "b", n)) / n
    assert lost == pytest.approx(1 - 0.8 * (1 - 0.0625), abs=0.015)


# ------------------------------------------------------------------ range, partition, degrade


def test_range_drop():
    m = LinkModel(LinkConfig(range=1.25), seed=1)
    assert m.decide("a", "b", 1.0, 1.25) == 1.0  # on the edge: delivered
    assert m.decide("a", "b", 1.0, 1.2501) is None
    assert m.decide("a", "b", 1.0, math.nan) is None
    assert m.decide("a", "b", 1.0, math.inf) is None
    assert (m.sent, m.delivered, m.dropped, m.dropped_range) == (4, 1, 3, 3)
    assert LinkModel(LinkConfig(), 1).decide("a", "b", 0.0, 1e9) == 0.0  # default: no range


def test_partition_and_heal():
    m = LinkModel(LinkConfig(range=1.25), seed=1)
    m.partition(["a"])
    assert m.is_partitioned("a")
    assert m.decide("a", "b", 0.0, 0.5) is None  # from
    assert m.decide("b", "a", 0.0, 0.5) is None  # to
    assert m.decide("b", "c", 0.0, 0.5) == 0.0  # others unaffected
    m.partition("c")  # a bare string is one id
    assert m.decide("b", "c", 0.0, 0.5) is None
    m.heal(["a"])
    assert m.decide("a", "b", 0.0, 0.5) == 0.0 and m.decide("b", "c", 0.0, 0.5) is None
    m.heal()
    assert m.decide("b", "c", 0.0, 0.5) == 0.0
    assert m.dropped_partition == m.dropped == 4
    assert m.counters() == {"sent": 7, "delivered": 3, "dropped": 4, "dropped_range": 0,
                            "dropped_loss": 0, "dropped_partition": 4}


def test_degrade_override():
    m = LinkModel(LinkConfig(range=1.25), seed=1)
    bad = LinkConfig(delay=0.3, loss=0.5, range=1.25)
    m.set_override(["a"], bad)
    assert m.link_config("a", "b") == bad == m.link_config("b", "a")
    assert m.link_config("b", "c") == m.config
    assert m.decide("b", "c", 0.0, 0.5) == 0.0
    res = [m.decide("a", "b", 0.0, 0.5) for _ in range(4000)]
    assert set(res) == {None, 0.3}
    assert 0.45 < sum(r is None for r in res) / 4000 < 0.55
    # Both ends degraded: the worse of each field.
    m.set_override(["b"], LinkConfig(delay=0.1, jitter=0.05, loss=0.0, range=0.8))
    assert m.link_config("a", "b") == LinkConfig(0.3, 0.05, 0.5, None, 0.8)
    assert m.decide("a", "b", 0.0, 1.0) is None  # the override's shorter range applies
    m.set_override(["a", "b"], None)
    assert m.decide("a", "b", 0.0, 0.5) == 0.0 and m.override_of("a") is None


# ------------------------------------------------------------------ delay line


def test_delay_line_ordering_and_exact_time():
    d = DelayLine()
    d.push(0.30, "c")
    d.push(0.10, "a1")
    d.push(0.20, "b")
    d.push(0.10, "a2")  # same time: push order
    assert len(d) == 4 and d.next_time() == 0.10
    assert d.pop_due(0.0999) == []
    assert d.pop_due(0.10) == ["a1", "a2"]  # due exactly now
    assert d.pop_due(0.25) == ["b"]
    assert d.pop_due(0.25) == []
    assert d.pop_due(10.0) == ["c"]
    assert len(d) == 0 and d.next_time() is None


def test_delay_line_absorbs_float_rounding_of_step_times():
    # 0.1 + 0.05 != 15 * 0.01 in binary; a message due "at step 15" must come out at step 15.
    d = DelayLine()
    d.push(0.1 + 0.05, "m")
    assert 0.1 + 0.05 > 15 * 0.01
    assert d.pop_due(15 * 0.01) == ["m"]


def test_delay_line_deterministic_with_payloads_that_do_not_compare():
    d = DelayLine()
    d.push(1.0, {"x": 1})
    d.push(1.0, {"x": 2})  # dicts are unorderable: the counter breaks the tie
    assert d.pop_due(1.0) == [{"x": 1}, {"x": 2}]
    with pytest.raises(ValueError):
        d.push(math.nan, "x")


def test_model_and_delay_line_together():
    m = LinkModel(LinkConfig(delay=0.05, jitter=0.02, loss=0.1), seed=4)
    d = DelayLine()
    dt, sent = 0.01, 0
    got: list[tuple[int, float]] = []
    for k in range(2000):
        t = k * dt
        for item in d.pop_due(t):
            got.append((item, t))
        if k < 1000:
            at = m.decide("a", "b", t, 0.5)
            sent += 1
            if at is not None:
                d.push(at, k)
    assert len(got) == m.delivered and len(d) == 0
    for k, t_rx in got:
        assert 0.05 - 1e-9 <= t_rx - k * dt <= 0.07 + dt

"""bench.decision's replayed benchmark times the calls a run really made."""

import copy

from bench import decision
from protocol.decision import decide


def test_recorded_calls_replay_to_the_decisions_the_run_made():
    kept = decision.record_calls("paper-20-classB", 4.5, keep=3, duration=20.0)
    assert max(kept) >= 8  # the longer range does give the counts the table reports
    n_calls = 0
    for n, pool in kept.items():
        assert 1 <= len(pool) <= 3
        for args, dec in pool:
            assert len(args[4]) == n
            # replayed on a copy, so that the kept Memory stays as the run had it
            assert decide(*copy.deepcopy(args)) == dec
            n_calls += 1
    assert n_calls >= 3 * 8


def test_reservoir_is_seeded():
    def kept(seed):
        got = decision.record_calls("circle", 1.25, keep=2, duration=3.0, seed=seed)
        return {n: [d for _a, d in p] for n, p in got.items()}
    # the same seed, the same sample; another seed, another sample (so the seed is used)
    assert kept(5) == kept(5)
    assert kept(5) != kept(6)


def test_a_crowd_that_can_exist_keeps_every_two_bodies_d_m_apart():
    import math

    import numpy as np

    from protocol.params import Params

    params = Params()
    rng = np.random.default_rng(3)
    b_near = 0
    for _ in range(40):
        _theta, _goal, nbrs = decision._crowd_situation(rng, 8, params)
        assert len(nbrs) == 8 and sum(nb.is_b for nb in nbrs) == 2
        bodies = [(0.0, 0.0)] + [(nb.x, nb.y) for nb in nbrs]
        least = min(math.dist(p, q) for i, p in enumerate(bodies) for q in bodies[i + 1:])
        assert least >= params.d_m + decision._CROWD_GAP
        # as near as they can stand: the nearest in its band, the farthest in the second
        # ring (the first holds about six at d_m)
        near = sorted(math.hypot(nb.x, nb.y) for nb in nbrs)
        assert near[0] < params.d_c and near[-1] < 2 * params.d_m + 0.1
        b_near += any(nb.is_b and math.hypot(nb.x, nb.y) < params.d_c for nb in nbrs)
    # class-B come in a random order, so a class-B is within d_c in most situations
    # (where the guard runs), not in all
    assert 20 <= b_near < 40
    # seeded
    a = decision._crowd_situation(np.random.default_rng(9), 8, params)
    b = decision._crowd_situation(np.random.default_rng(9), 8, params)
    assert a == b


def test_the_counted_loop_runs_and_the_counts_read_as_a_sentence():
    from bench.decision import COUNT_PASSES, counted_passes, counts_paragraph

    counted_passes(1)  # what callgrind runs (python -m bench.decision count N)
    assert "not measured (no valgrind here" in counts_paragraph(None)
    text = counts_paragraph({"c": 137_600.0, "python": 778_500.0})
    assert "`c` kernel 137.6 k; `python` kernel 778.5 k (5.7× fewer on the compiled" in text
    assert f"{COUNT_PASSES} passes" in text
    assert "5.7×" not in counts_paragraph({"python": 778_500.0})


def test_the_counted_loop_s_command_line_says_how_to_use_it():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "bench.decision"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 1 and "usage: python -m bench.decision count PASSES" in r.stderr

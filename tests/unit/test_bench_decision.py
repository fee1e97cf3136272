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
    a = decision.record_calls("circle", 1.25, keep=2, duration=3.0, seed=5)
    b = decision.record_calls("circle", 1.25, keep=2, duration=3.0, seed=5)
    assert {n: [d for _a, d in p] for n, p in a.items()} == \
        {n: [d for _a, d in p] for n, p in b.items()}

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

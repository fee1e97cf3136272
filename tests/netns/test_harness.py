"""The harness's own reading of a run (no namespaces needed)."""

from netns_harness import braked_at


def test_braked_at_asks_for_the_brake_over_the_whole_sample_before_the_breach():
    # the breach's speed is measured over [t - 0.05, t]: the robot stood for the brake
    # only if a span covers all of it
    s = {"brakes": {"a01": [[10.0, 12.0]]}}
    assert braked_at(s, "a01", 10.05) and braked_at(s, "a01", 12.0)
    assert not braked_at(s, "a01", 10.02)  # it moved (or stood by itself) before 10.0
    assert not braked_at(s, "a01", 12.05)  # its controls were back at 12.0
    assert not braked_at(s, "a02", 11.0) and not braked_at({}, "a01", 11.0)

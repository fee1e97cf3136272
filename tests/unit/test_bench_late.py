"""bench.late: zfleet sim with late controls (docs/reliability.md §2 has its figures)."""

from __future__ import annotations

from bench import late, scan


def test_no_lateness_is_the_plain_run_and_decide_is_restored():
    import world.sim as ws

    orig = ws.decide
    r = late.run((0.0, 6.0, "plan", "four-way", 1))
    assert ws.decide is orig
    plain = scan.run_one(("four-way", 1, "ideal"))
    assert (r["viol"], r["conv"], r["AA"], r["AB"]) == (
        plain["violations"], plain["converged"], plain["min_distance"]["AA"],
        plain["min_distance"]["AB"])


def test_late_controls_change_the_run_the_same_way_each_time():
    plain = late.run((0.0, 6.0, "plan", "four-way", 1))
    plan = late.run((0.3, 6.0, "plan", "four-way", 1))
    hold = late.run((0.3, 6.0, "hold", "four-way", 1))
    assert plan["AA"] != plain["AA"] and hold["AA"] != plain["AA"]
    assert late.run((0.3, 6.0, "plan", "four-way", 1)) == plan  # seeded


def test_bad_arguments_are_refused(capsys):
    assert late.main([]) == 2
    assert late.main(["1.0", "6", "plan", "ring", "0", "1"]) == 2  # F must be < 1
    assert late.main(["0.2", "6", "plan", "nosuch", "0", "1"]) == 2
    assert late.main(["0.2", "6", "brake", "ring", "0", "1"]) == 2
    assert "nosuch" in capsys.readouterr().err


def test_a_horizon_variant_sets_the_plan_length():
    """``h3`` runs with robust.plan_horizon = 3 s, which changes a late run's
    outcome from the default 1 s plan's; ``half`` is not mistaken for one."""
    assert late._horizon("h3") and late._horizon("h0.5")
    assert not any(late._horizon(v) for v in ("half", "hold", "h0", "h", "hx", "plan"))
    plan = late.run((0.3, 6.0, "plan", "four-way", 1))
    h3 = late.run((0.3, 6.0, "h3", "four-way", 1))
    assert h3 != plan
    assert late.run((0.3, 6.0, "half", "four-way", 1))["conv"] >= 0


def test_a_bad_horizon_is_refused(capsys):
    assert late.main(["0.2", "6", "h0", "ring", "0", "1"]) == 2
    assert late.main(["0.2", "6", "hx", "ring", "0", "1"]) == 2
    assert "h0" in capsys.readouterr().err

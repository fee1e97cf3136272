"""The fault sweep (bench/faults.py): its machinery on a tiny grid, and, marked
slow, the acceptance-style properties on a moderate one."""

from __future__ import annotations

import re

import pytest

from bench import faults
from bench.faults import default_cells, grid_cell, run_sweep, section, stats


def test_tiny_sweep_produces_a_table_and_heat_maps(tmp_path):
    cells = [grid_cell(0.0, 0.0), grid_cell(0.1, 0.1)]
    sw = run_sweep(["circle"], cells, [1], workers=1, duration=75.0)
    assert len(sw.runs) == 2
    assert sw.picks[("circle", 0)] is not None  # the fault-free run found an encounter
    ideal = stats(sw.cell_runs("circle", "d0-l0"))
    lossy = stats(sw.cell_runs("circle", "d0.1-l0.1"))
    for st in (ideal, lossy):
        assert st.runs == 1
        assert 0.8 <= st.aa < 5.0  # safe, and the agents did meet
        assert st.ab is None  # no class-B in circle
        assert st.collisions == 0 and st.violations == 0
        assert st.arrived_mean == st.arrived_min == 100.0  # 8 of 8 in 75 s (~60 s needed)
    # Ideal: mostly one control period (Jacobi); a body re-entering R_c is first
    # matched with its last message from before it left, at most stale_timeout old.
    assert 0.05 <= ideal.age_p99 <= 0.5
    assert lossy.age_p99 >= 0.15 and lossy.age_p99 > ideal.age_p99  # delay + one period

    body, heads = section(sw, tmp_path / "img", "img", quick=True)
    rows = [line for line in body.splitlines() if line.startswith("| 0")]
    assert [r.split("|")[1].strip() for r in rows] == ["0 s / 0 %", "0.1 s / 10 %"]
    assert "### circle" in body and "![min_distance](img/faults_min_distance.png)" in body
    for name in ("min_distance", "arrivals", "violations"):
        png = tmp_path / "img" / f"faults_{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    (h,) = heads
    assert h["scenario"] == "circle" and h["runs"] == 2 and h["collisions"] == 0
    assert 0.8 <= h["min_d"] < 5.0

    # Regeneration rewrites only the marked block.
    doc = f"# Title\n\nhand-written\n\n{faults.START}\nold\n{faults.END}\n\nmore prose\n"
    new = faults.render(doc, body)
    assert new.startswith("# Title\n\nhand-written\n\n") and new.endswith("\n\nmore prose\n")
    assert "\nold\n" not in new and body.strip() in new
    assert faults.render(new, body) == new
    assert re.search(re.escape(faults.START) + ".*" + re.escape(faults.END), new, re.S)


def test_fault_cell_targets_an_agent_in_conflict(tmp_path):
    kill = next(c for c in default_cells() if c.key == "kill-ideal")
    sw = run_sweep(["crossing"], [grid_cell(0.0, 0.0), kill], [1], workers=1, duration=40.0)
    target, at = sw.picks[("crossing", 0)]
    assert target in {"w1", "w2", "e1", "e2", "s1", "s2", "n1", "n2"} and 1.0 <= at < 40.0
    (run,) = sw.cell_runs("crossing", "kill-ideal")
    assert run["faults"] == ["kill"] and run["can_arrive"] == 7  # the dead one cannot
    assert run["collisions"] == 0


@pytest.mark.slow
def test_acceptance_properties_on_circle_and_crossing():
    """No collision anywhere; no violation up to 0.2 s delay with 30 % loss;
    at least 90 % of class-A agents arrive in every run. (paper-20-classB does
    not meet these under impaired channels: docs/reliability.md.)"""
    scenarios = ["circle", "crossing"]
    cells = default_cells()
    # two seeds per impaired cell (`make faults` runs eight): three made this one test
    # 96 s of the suite on a slow machine
    sw = run_sweep(scenarios, cells, [1, 2], workers=2)
    failures = []
    for scen in scenarios:
        for c in cells:
            st = stats(sw.cell_runs(scen, c.key))
            assert st is not None, (scen, c.key)
            if st.collisions:
                failures.append((scen, c.key, "collision", st.collisions))
            if (c.group == "grid" and c.delay <= 0.2 + 1e-9 and c.loss <= 0.3 + 1e-9
                    and st.violations):
                failures.append((scen, c.key, "violation", st.violations))
            if st.arrived_min < 90.0:
                failures.append((scen, c.key, "arrivals", st.arrived_min))
    assert not failures, failures


@pytest.mark.slow
def test_class_b_crowd_has_no_violation_up_to_0_2_s_delay_with_30_percent_loss():
    """paper-20-classB on the channel grid up to 0.2 s delay (jitter delay/3) and 30 %
    loss: nobody closer than d_m, everyone arrives. (At 0.3 s it still has violating
    runs: docs/reliability.md §7.)"""
    cells = [c for c in default_cells()
             if c.group == "grid" and c.delay <= 0.2 + 1e-9 and c.loss <= 0.3 + 1e-9]
    assert len(cells) == 9
    sw = run_sweep(["paper-20-classB"], cells, [1, 2], workers=2)
    failures = []
    for c in cells:
        st = stats(sw.cell_runs("paper-20-classB", c.key))
        if st.collisions or st.violations or st.arrived_min < 100.0:
            failures.append((c.key, st.collisions, st.violations, st.arrived_min))
    assert not failures, failures


# The one violating run of the class-B sweeps at seeds 1-8 (404 runs) from the pincer
# escape's rules of 2026-12-24 (docs/reliability.md §2, "what the plan did not see") to
# the turn in place of the same day, late: a11's planned escape flipped between opposite
# directions as a07 came and went at R_c, and each turn took the heading law's time.
FLIPPED = ("paper-20-classB", "d0-l0.5", 2)


@pytest.mark.slow
def test_no_collision_in_the_class_b_sweeps():
    """The sweep's class-B scenarios on every cell: no collision, and each
    kill cell's other agents all arrive. One seed of each (`make faults` runs eight). A
    class-B driving into the robot a kill cell killed (it avoids no one, and neither
    does a dead robot: a B–B pair, world.safety) is not a collision; the sweep reports
    it apart, and it does happen here."""
    cells = default_cells()
    sw = run_sweep(["paper-20-classB", faults.RANDOM], cells, [2], workers=2)
    assert {r["scenario"] for r in sw.runs} == {"paper-20-classB", faults.RANDOM}
    assert len(sw.runs) == 2 * len(cells)
    hits, dead = [], 0
    for r in sw.runs:
        if r["collisions"] or r["violations"]:
            hits.append((r["scenario"], r["instance"], r["cell"], r["violation_pairs"]))
        dead += r["dead_b_collisions"]
        if r["dead_b"]:
            assert r["cell"].startswith(("kill", "pause")), r  # only where a robot stopped
        if r["cell"].startswith("kill"):
            assert r["faults"] == ["kill"]
            assert r["arrived"] == r["can_arrive"], (r["scenario"], r["cell"])
    assert hits == [], hits
    # what is left out is real: in paper-20-classB b04 drives over the spot where a11 died
    assert dead >= 1


@pytest.mark.slow
def test_the_sweep_run_whose_plan_flipped_is_clean():
    from protocol.scenario import load_scenario
    from world.sim import simulate

    name, key, seed = FLIPPED
    cell = next(c for c in default_cells() if c.key == key)
    s = simulate(load_scenario(name, [*cell.channel, f"sim.seed={seed}"])).summary
    assert s["violations"] == 0 and s["collisions"] == 0, s["violation_pairs"]

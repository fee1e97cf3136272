"""``--out``: a folder that cannot take the outputs is refused before the run (exit 2,
naming it), and a write that fails after the run prints the summary instead of losing
it (exit 1). In process, through ``world.cli.main``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from world.cli import _warn_if_late, main, prepare_out

SHORT = ["--set", "sim.duration=0.5", "--no-plots"]


@pytest.mark.parametrize("command", [["sim"], ["run"], ["world"], ["compose"]])
def test_an_out_that_is_a_file_is_refused_before_anything_runs(tmp_path, capsys, command,
                                                               monkeypatch):
    import world.sim

    monkeypatch.setattr(world.sim, "simulate", lambda *a, **k: pytest.fail("it ran"))
    a_file = tmp_path / "taken"
    a_file.write_text("keep me")
    extra = SHORT if command[0] != "compose" else []
    assert main([*command, "circle", "--out", str(a_file), *extra]) == 2
    err = capsys.readouterr().err
    assert f"--out {a_file}: exists and is not a folder" in err
    assert a_file.read_text() == "keep me"


def test_an_out_that_cannot_be_created_is_named(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert main(["sim", "circle", "--out", str(tmp_path / "file" / "run"), *SHORT]) == 2
    assert "cannot create the output folder" in capsys.readouterr().err


def test_prepare_out_makes_the_folder_and_its_parents(tmp_path):
    out = tmp_path / "a" / "b"
    assert prepare_out(out) is None and out.is_dir()
    assert prepare_out(out) is None  # an existing folder is fine


def test_a_write_that_fails_after_the_run_prints_the_summary(tmp_path, capsys, monkeypatch):
    from world.core import WorldCore

    def full(self, out, summary, plots=True):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(WorldCore, "write_outputs", full)
    assert main(["sim", "circle", "--out", str(tmp_path / "run"), *SHORT]) == 1
    cap = capsys.readouterr()
    summary = json.loads(cap.out)
    assert summary["scenario"] == "circle" and summary["agents"]["A"] == 8
    assert "No space left on device" in cap.err and "the summary is above" in cap.err


@pytest.mark.parametrize("name,slug", [("../../../etc/x", "etc-x"), ("My Run! ü", "My-Run"),
                                       ("..", "scenario"), ("circle", "circle")])
def test_the_default_out_stays_under_runs_whatever_the_scenario_is_called(name, slug,
                                                                          tmp_path,
                                                                          monkeypatch):
    from world.cli import default_out

    monkeypatch.chdir(tmp_path)
    out = default_out(name, "sim")
    assert out.parent == Path("runs") and out.name.endswith(f"-sim-{slug}")
    assert (tmp_path / out).resolve().parent == (tmp_path / "runs").resolve()


def test_an_out_whose_name_the_system_refuses_is_named_not_a_traceback(tmp_path, capsys):
    """(Path.exists() itself raises for some: a name too long here, a parent we may not
    search for an unprivileged user.)"""
    out = tmp_path / ("x" * 300) / "run"
    assert main(["sim", "circle", "--out", str(out), *SHORT]) == 2
    assert "cannot create the output folder: File name too long" in capsys.readouterr().err


def test_the_world_checks_its_out_without_making_it(tmp_path):
    """zfleet world creates its folder only when it writes: a run that never starts
    (no agents, a Zenoh error) leaves no empty folder behind."""
    out = tmp_path / "a" / "b"
    assert prepare_out(out, create=False) is None and not (tmp_path / "a").exists()
    (tmp_path / "f").write_text("")
    assert "is not a folder" in prepare_out(tmp_path / "f" / "b", create=False)


def test_compose_refuses_an_out_with_a_file_where_a_folder_goes(tmp_path, capsys):
    (tmp_path / "zenoh").write_text("")
    assert main(["compose", "circle", "--out", str(tmp_path)]) == 2
    assert "cannot write the project" in capsys.readouterr().err


def test_run_refuses_an_out_whose_logs_is_a_file_before_starting_anything(tmp_path, capsys,
                                                                          monkeypatch):
    import world.launcher

    monkeypatch.setattr(world.launcher.Fleet, "start_all", lambda self: pytest.fail("started"))
    (tmp_path / "logs").write_text("")
    assert main(["run", "circle", "--out", str(tmp_path)]) == 2
    assert f"{tmp_path / 'logs'}: exists and is not a folder" in capsys.readouterr().err


@pytest.mark.parametrize("mode,pacing,missed,applied,warned", [
    ("run", "speed 40", 705, 95, True),  # measured: 4 agents at --speed 40 on 2 cores
    ("run", "speed 1", 4, 796, False),  # 0.5 %: the odd late period is not news
    ("run", "speed 1", 50, 750, True),
    ("run", "lockstep", 700, 100, False),  # lock-step waits: nothing is ever late
    ("sim", None, 700, 100, False),
    ("run", "speed 1", 0, 0, False),  # no live agent, no period
])
def test_a_real_time_run_whose_controls_were_often_late_says_so(mode, pacing, missed, applied,
                                                                warned, capsys):
    summary = {"mode": mode, "runtime": {"deadline_misses": missed, "control_steps": applied}}
    if pacing:
        summary["pacing"] = pacing
    _warn_if_late(summary)
    err = capsys.readouterr().err
    assert ("warning:" in err) is warned
    if warned:
        assert f"{missed} of {missed + applied} control periods" in err and pacing in err


def test_the_outcome_lines_carry_the_warning(capsys, tmp_path):
    from world.cli import _print_outcome

    summary = {"scenario": "s", "mode": "run", "pacing": "speed 40", "collisions": 0,
               "violations": 0, "converged": 0, "agents": {"A": 4, "B": 0},
               "min_distance": {"AA": 1.0, "AB": None}, "time_to_converge": None,
               "runtime": {"deadline_misses": 705, "control_steps": 95}}
    _print_outcome(summary, tmp_path)
    out = capsys.readouterr()
    assert "705 of 800 control periods" in out.err and "outputs in" in out.out

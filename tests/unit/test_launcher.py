"""zfleet run's launcher: the command lines it gives its children (no process started).

Each child's argv is parsed back with that child's own parser, so the test checks
what the world and the agents will actually load, not the strings."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

from protocol.scenario import DEFAULT_SCENARIO, load_scenario
from world import launcher
from world.launcher import Fleet

KILL = 'faults=[{at = 2.0, kind = "kill", targets = ["a01"]}]'


class _Recorder(Fleet):
    """A Fleet that records argv instead of starting processes."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.argvs: list[list[str]] = []

    def _spawn(self, argv, log_name):
        self.argvs.append(argv)
        return _FakeProc(len(self.argvs))


class _FakeProc:
    def __init__(self, pid: int) -> None:
        self.pid = pid


def _fleet(tmp_path: Path, spec: str | None, overrides: list[str], **kw) -> _Recorder:
    sc = load_scenario(spec, overrides)
    opts = dict(speed=2.0, lockstep=False, endpoint="tcp/127.0.0.1:7447", verbose=0)
    opts.update(kw)
    f = _Recorder(sc, spec, overrides, tmp_path, **opts)
    f.start_all()
    return f


def _parse(argv: list[str]) -> argparse.Namespace:
    """argv as the child will read it: ``python -m world|agent ARGS``."""
    assert argv[0] == sys.executable and argv[1] == "-m"
    p = argparse.ArgumentParser()
    if argv[2] == "world":
        from world.process import add_world_args
        add_world_args(p)
    else:
        assert argv[2] == "agent"
        from agent.process import add_agent_args
        add_agent_args(p)
    return p.parse_args(argv[3:])


def test_every_child_loads_the_launchers_scenario_even_with_zfleet_scenario_set(
        tmp_path, monkeypatch):
    """The compose images set $ZFLEET_SCENARIO, which the world and agent CLIs take as
    their default. A launcher run without a scenario argument loads the bundled
    default, so it must name it, or its children would load the other one."""
    monkeypatch.setenv("ZFLEET_SCENARIO", "circle")
    f = _fleet(tmp_path, None, ["sim.duration=5"])
    assert f.sc.name == DEFAULT_SCENARIO
    assert len(f.argvs) == 1 + len(f.sc.class_a)
    for argv in f.argvs:
        args = _parse(argv)
        assert args.scenario == DEFAULT_SCENARIO
        assert args.overrides == ["sim.duration=5"]
        assert load_scenario(args.scenario, args.overrides) == f.sc


def test_paths_that_start_with_a_dash_are_not_read_as_flags(tmp_path, monkeypatch):
    """A scenario file "-x.toml" and an --out "-run": the scenario goes last, after
    "--", and the world's folder as --out=PATH."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "-x.toml").write_text(_bundled("circle"))
    sc = load_scenario("-x.toml")
    f = _Recorder(sc, "-x.toml", [], Path("-run"), speed=1.0, lockstep=False,
                  endpoint="tcp/127.0.0.1:7447")
    f.start_all()
    w = _parse(f.argvs[0])
    assert w.scenario == "-x.toml" and w.out == Path("-run")
    assert all(_parse(a).scenario == "-x.toml" for a in f.argvs[1:])


def _bundled(name: str) -> str:
    from importlib import resources

    return resources.files("protocol").joinpath("scenarios", f"{name}.toml").read_text()


def test_the_world_gets_out_endpoint_pacing_and_plots(tmp_path):
    f = _fleet(tmp_path, "crossing", [], lockstep=True, plots=False)
    w = _parse(f.argvs[0])
    assert w.out == tmp_path and w.listen == ["tcp/127.0.0.1:7447"]
    assert w.speed == 2.0 and w.lockstep and w.no_plots
    assert not w.signalled  # no process faults: nobody signals anything


def test_the_world_is_signalled_only_when_the_launcher_applies_process_faults(tmp_path):
    assert _parse(_fleet(tmp_path, "circle", [KILL]).argvs[0]).signalled
    part = 'faults=[{at = 2.0, kind = "partition", targets = ["a01"]}]'
    assert not _parse(_fleet(tmp_path, "circle", [part]).argvs[0]).signalled


def test_each_agent_gets_its_id_and_connects_to_the_worlds_endpoint(tmp_path):
    f = _fleet(tmp_path, "circle", [])
    ids = []
    for argv in f.argvs[1:]:
        a = _parse(argv)
        assert a.connect == ["tcp/127.0.0.1:7447"] and a.speed == 2.0 and not a.lockstep
        ids.append(a.id)
    assert ids == [s.id for s in f.sc.class_a]
    assert f.history == {i: [k + 2] for k, i in enumerate(ids)}


def test_a_restart_starts_the_agent_again_with_the_same_command(tmp_path, monkeypatch):
    f = _fleet(tmp_path, "circle", [KILL])
    first = f.agents["a01"]
    sent = []
    first.send_signal = sent.append
    first.wait = lambda timeout=None: 0
    f.apply("restart", ("a01",), 2.0, 2.0)
    assert sent == [launcher.signal.SIGKILL]
    assert f.argvs[-1] == f.argvs[1 + [s.id for s in f.sc.class_a].index("a01")]
    assert len(f.history["a01"]) == 2 and f.agents["a01"] is not first
    assert f.applied == [{"at": 2.0, "kind": "restart", "targets": ["a01"],
                          "applied_at": 2.0, "by": "launcher"}]


@pytest.mark.parametrize("kind,sig", [("kill", "SIGKILL"), ("pause", "SIGSTOP"),
                                      ("resume", "SIGCONT")])
def test_process_faults_send_their_signal_and_say_when_late(tmp_path, kind, sig, caplog):
    import logging

    f = _fleet(tmp_path, "circle", [KILL])
    sent = []
    f.agents["a02"].send_signal = sent.append
    with caplog.at_level(logging.WARNING, logger="world.launcher"):
        f.apply(kind, ("a02", "nobody"), 3.0, 2.0)
    assert sent == [getattr(launcher.signal, sig)]
    assert f.applied[-1]["targets"] == ["a02"]  # an unknown id is skipped, not faked
    assert "1.00 s after its time" in caplog.text


def test_a_run_likely_to_overload_the_machine_is_warned_of_before_it_starts():
    from world.launcher import overload_warning

    # measured on 2 cores with 16 agents at 20 Hz: --speed 2 kept up, 4 collided
    assert overload_warning(16, 2.0, 0.05, False, 2) is None
    w = overload_warning(16, 4.0, 0.05, False, 2)
    assert w and "1280 decisions a second" in w and "--lockstep" in w and "--speed 2" in w
    assert overload_warning(16, 4.0, 0.05, False, 4) is None  # twice the cores
    assert overload_warning(16, 4.0, 0.05, True, 2) is None  # lock-step is never late
    assert overload_warning(30, 1.0, 0.01, False, 2)  # a 10 ms period is 5x the work
    assert overload_warning(0, 100.0, 0.05, False, 1) is None

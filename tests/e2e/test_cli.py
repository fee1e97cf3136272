"""zfleet sim and zfleet validate from the command line."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest

from tests.e2e.conftest import ENV, ZFLEET


def run(*args, **kw):
    return subprocess.run([ZFLEET, *args], capture_output=True, text=True, env=ENV,
                          timeout=300, **kw)


def test_sim_writes_summary_trajectories_and_plots(tmp_path):
    out = tmp_path / "out"
    r = run("sim", "circle", "--set", "sim.duration=15", "--out", str(out))
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "sim" and s["scenario"] == "circle" and s["duration"] == 15.0
    for f in ("trajectory.npz", "trajectory.csv", "trajectories.png", "min_distance.png"):
        assert (out / f).stat().st_size > 0, f
    assert (out / "trajectories.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "collisions 0" in r.stdout
    assert "not counted" not in r.stdout


def test_sim_says_what_it_left_out_of_the_counts(tmp_path):
    """A class-B driving into a killed robot is a B–B pair: not in the counts, but in
    the summary and in what the command prints."""
    from tests.support.scenarios import dead_in_the_road

    f = tmp_path / "road.toml"
    f.write_text(dead_in_the_road(25.0))
    r = run("sim", str(f), "--no-plots", "--out", str(tmp_path / "out"), "--set",
            'faults=[{at = 0.1, kind = "kill", targets = ["a01"]}]')
    assert r.returncode == 0, r.stderr
    assert "collisions 0, violations 0" in r.stdout
    assert "not counted: 1 pair(s) within d_m" in r.stdout and "a01-b01" in r.stdout


def test_validate_good_and_bad(tmp_path):
    assert run("validate", "paper-20-classB").returncode == 0
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[params]\nd_c = 0.5\n[sim]\ndurattion = 3\n'
                   '[[agents]]\nid = "a1"\nclass = "A"\nstart = [0, 0, 0]\ngoal = [1, nan]\n')
    r = run("validate", str(bad))
    assert r.returncode == 2
    assert "sim.durattion" in r.stderr and "duration" in r.stderr  # typo named, with a hint
    assert "params" in r.stderr
    assert "agents[0].goal" in r.stderr


def test_validate_and_sim_note_a_turn_rate_below_the_validated_one(tmp_path):
    # valid, so exit 0, but the note names the field and says what was measured
    r = run("validate", "paper-20-classB", "--set", "params.omega_max=2.0")
    assert r.returncode == 0 and "ok" in r.stdout
    assert "note: params.omega_max: 2 rad/s with class-B agents" in r.stderr
    assert "8 of 48" in r.stderr
    assert "note:" not in run("validate", "paper-20-classB").stderr
    r = run("sim", "paper-20-classB", "--set", "params.omega_max=2.0", "--set",
            "sim.duration=0.5", "--no-plots", "--out", str(tmp_path / "o"))
    assert r.returncode == 0 and "note: params.omega_max" in r.stderr


def test_bad_input_exits_2_naming_the_field(tmp_path):
    r = run("sim", "circle", "--set", "channel.loss=1.5", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "channel.loss" in r.stderr
    r = run("sim", "no-such-scenario")
    assert r.returncode == 2 and "no-such-scenario" in r.stderr
    r = run("sim", "circle", "--set", "sim.nope=1")
    assert r.returncode == 2 and "sim.nope" in r.stderr
    assert not (tmp_path / "o").exists()  # nothing written for a refused run


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_an_interrupted_sim_exits_1(sig, tmp_path):
    # interfaces.md: 0 a completed run, 2 bad input, 1 anything else (not 130 / 143)
    # As from a terminal: tests/suite.sh runs this suite as a background job, whose
    # SIGINT the shell ignores, and Python keeps an ignored SIGINT ignored
    p = subprocess.Popen([ZFLEET, "sim", "--set", "sim.duration=100000", "--no-plots",
                          "--out", str(tmp_path / "o")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=ENV,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(3.0)  # into the run (imports and set-up take about 1 s)
    p.send_signal(sig)
    try:
        _, stderr = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()  # not left running after a failure
        p.communicate()
        raise
    assert p.returncode == 1, stderr
    assert "interrupted" in stderr


def test_sim_is_the_same_on_either_kernel_and_a_bad_kernel_is_refused(tmp_path):
    """ZFLEET_KERNEL=python runs decide()'s searches on the pure-Python reference: the
    trajectory is the compiled kernel's, byte for byte."""
    import os

    from protocol.decision import _fast

    outs = {}
    for kernel in ("c", "python") if _fast is not None else ("python",):
        out = tmp_path / kernel
        r = subprocess.run([ZFLEET, "sim", "paper-20-classB", "--set", "sim.duration=25",
                            "--no-plots", "--out", str(out)], capture_output=True,
                           text=True, env={**ENV, "ZFLEET_KERNEL": kernel}, timeout=300)
        assert r.returncode == 0, r.stderr
        with np.load(out / "trajectory.npz") as z:
            outs[kernel] = {k: z[k] for k in z.files}
    first = next(iter(outs.values()))
    for got in outs.values():
        assert got.keys() == first.keys()
        for k in first:  # (class-B have no goal: NaN)
            assert np.array_equal(got[k], first[k], equal_nan=got[k].dtype.kind == "f"), k
    r = subprocess.run([ZFLEET, "validate", "paper-20"], capture_output=True, text=True,
                       env={**os.environ, **ENV, "ZFLEET_KERNEL": "fast"}, timeout=60)
    assert r.returncode == 2
    assert "error: ZFLEET_KERNEL: kernel 'fast' is not one of c, python" in r.stderr

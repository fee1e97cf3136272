"""The zenoh flags of zfleet world / agent / health: bad values are named (exit 2 in
the CLIs, which turn ValueError into it), not tracebacks from inside Zenoh."""

from __future__ import annotations

import argparse

import pytest

from agent.net import (
    ONE_HOST_ENDPOINT,
    add_zenoh_args,
    config_from_args,
    one_host_default,
    positive,
)
from world.cli import main


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    return p.parse_args(list(argv))


@pytest.mark.parametrize("argv,named,reason", [
    (["-l", "nonsense"], "--listen ['nonsense']", "Endpoints must be of the form"),
    (["-e", "tcp-127.0.0.1"], "--connect ['tcp-127.0.0.1']", "Endpoints must be"),
    (["--cfg", "mode:nope"], "--cfg mode:nope", "expected"),
    (["--cfg", "transport/link/tx/lease:\"x\""], "--cfg transport/link/tx/lease", "number"),
    (["-c", "/nonexistent/zenoh.json5"], "--config /nonexistent/zenoh.json5",
     "No such file"),
])
def test_a_bad_zenoh_flag_is_named_with_zenohs_reason_and_no_rust_location(argv, named,
                                                                            reason):
    with pytest.raises(ValueError) as e:
        config_from_args(_args(*argv))
    text = str(e.value)
    assert text.startswith(named) and reason in text
    assert ".rs:" not in text and "Json5Err" not in text and "\n" not in text


def test_a_bad_zenoh_config_in_the_environment_is_named(monkeypatch, tmp_path):
    bad = tmp_path / "z.json5"
    bad.write_text("{ mode: ")
    monkeypatch.setenv("ZENOH_CONFIG", str(bad))
    with pytest.raises(ValueError, match=r"^\$ZENOH_CONFIG=.*cannot use this zenoh config"):
        config_from_args(_args())


@pytest.mark.parametrize("text", ["nan", "inf", "-5", "0", "soon"])
def test_timeouts_must_be_finite_and_positive(text):
    with pytest.raises(argparse.ArgumentTypeError):
        positive(text)
    assert positive("0.5") == 0.5


@pytest.mark.parametrize("argv", [
    ["world", "circle", "--start-timeout", "nan"],
    ["world", "circle", "--step-timeout", "0"],
    ["agent", "circle", "--id", "a01", "--world-timeout", "-1"],
    ["health", "--id", "a01", "--timeout", "nan"],
])
def test_the_clis_refuse_a_nan_or_negative_timeout(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "must be a finite number > 0" in capsys.readouterr().err


def test_the_world_refuses_a_bad_endpoint_before_it_starts(capsys):
    assert main(["world", "circle", "-l", "nonsense", "--start-timeout", "1"]) == 2
    assert "error: --listen ['nonsense']: Endpoints must be" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["run", "circle", "--speed", "1e7"], ["run", "circle", "--speed", "inf"],
    ["world", "circle", "--speed", "nan"], ["agent", "circle", "--id", "a01", "--speed", "0"],
    ["compose", "circle", "--out", "x", "--speed", "-1"],
])
def test_the_time_factor_is_finite_positive_and_within_what_the_wire_carries(argv, capsys):
    """Beyond protocol.wire.MAX_CLOCK_SPEED every clock message was refused as absurd and
    zfleet run died with a traceback after starting its agents."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and "--speed" in capsys.readouterr().err


def test_health_refuses_a_timeout_zenoh_cannot_take(capsys):
    assert main(["health", "--world", "--timeout", "1e300"]) == 2
    assert "error: --timeout 1e+300:" in capsys.readouterr().err


@pytest.mark.parametrize("argv,env,listen,connect", [
    # nothing said: the world listens where agents and probes started by hand look
    ([], None, [ONE_HOST_ENDPOINT], [ONE_HOST_ENDPOINT]),
    # anything said wins: no default beside it
    (["-e", "tcp/10.0.0.1:7447"], None, [], ["tcp/10.0.0.1:7447"]),
    (["-l", "tcp/0.0.0.0:7448"], None, ["tcp/0.0.0.0:7448"], []),
    (["-c", "z.json5"], None, [], []),
    ([], "z.json5", [], []),
    (["--cfg", "listen/endpoints:[\"tcp/0.0.0.0:7448\"]"], None, [], []),
    (["--cfg", "connect/endpoints:[\"tcp/10.0.0.1:7447\"]"], None, [], []),
    # a --cfg of another key does not say where
    (["--cfg", "transport/link/tx/lease:3000"], None, [ONE_HOST_ENDPOINT], [ONE_HOST_ENDPOINT]),
])
def test_the_one_host_default_fills_in_only_when_nothing_is_given(argv, env, listen,
                                                                  connect, monkeypatch):
    if env:
        monkeypatch.setenv("ZENOH_CONFIG", env)
    else:
        monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    world = _args(*argv)
    one_host_default(world, listen=True)
    agent = _args(*argv)
    one_host_default(agent, listen=False)
    assert world.listen == listen and world.connect == [e for e in connect if e in argv]
    assert agent.connect == connect and agent.listen == [e for e in listen if e in argv]


@pytest.mark.parametrize("argv,expect", [
    (["world", "circle", "--start-timeout", "0.1"], "listen"),
    (["agent", "circle", "--id", "a01"], "connect"),
    (["health", "--world"], "connect"),
])
def test_world_agent_and_health_take_the_one_host_default(argv, expect, monkeypatch,
                                                          tmp_path):
    import agent.net

    seen = {}

    def capture(args, **_kw):
        seen["listen"], seen["connect"] = list(args.listen), list(args.connect)
        raise ValueError("captured")  # each CLI turns this into exit 2, before any Zenoh

    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    monkeypatch.setattr(agent.net, "config_from_args", capture)
    if argv[0] == "world":
        argv = [*argv, "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    assert seen[expect] == [ONE_HOST_ENDPOINT]
    assert seen["connect" if expect == "listen" else "listen"] == []

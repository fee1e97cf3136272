"""zfleet's processes run Zenoh on one worker thread (agent/net.py ONE_THREAD_RUNTIME):
Zenoh must accept the setting and actually start no other runtime's workers. Each
case is a fresh interpreter: Zenoh reads $ZENOH_RUNTIME once, at its first session."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from tests.integration.conftest import free_port

ROOT = Path(__file__).resolve().parents[2]

PROBE = textwrap.dedent("""
    import argparse, json, os, pathlib, sys, threading
    from agent.net import add_zenoh_args, config_from_args
    import zenoh
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    args = p.parse_args(sys.argv[2:])
    conf = config_from_args(args)
    got = threading.Event()
    with zenoh.open(conf) as a:
        # a second session connected to the first: a live link, so that the rx and tx
        # runtimes have work (without one Zenoh never starts them)
        c2 = zenoh.Config()
        c2.insert_json5("scouting/multicast/enabled", "false")
        c2.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
        with zenoh.open(c2) as b:
            sub = b.declare_subscriber("zfleet/probe", lambda sample: got.set())
            pub = a.declare_publisher("zfleet/probe")
            for _ in range(50):
                pub.put(b"x")
                if got.wait(0.1):
                    break
            names = [t.read_text().strip()
                     for t in pathlib.Path("/proc/self/task").glob("*/comm")]
            sub.undeclare()
            pub.undeclare()
    print(json.dumps({"env": os.environ.get("ZENOH_RUNTIME"), "delivered": got.is_set(),
                      "threads": sorted(names)}))
""")


def _probe(env_runtime: str | None, *flags: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if env_runtime is not None:
        env["ZENOH_RUNTIME"] = env_runtime
    env["PYTHONPATH"] = str(ROOT)
    ep = f"tcp/127.0.0.1:{free_port()}"
    out = subprocess.run([sys.executable, "-c", PROBE, ep, "-l", ep, *flags], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _workers(threads: list[str]) -> dict[str, int]:
    count: dict[str, int] = {}
    for t in threads:
        rt, _, k = t.rpartition("-")
        if rt in ("app", "acc", "tx", "rx", "net") and k.isdigit():
            count[rt] = count.get(rt, 0) + 1
    return count


def test_a_zfleet_session_runs_zenoh_on_one_worker_thread():
    from agent.net import ONE_THREAD_RUNTIME

    got = _probe(None)
    assert got["env"] == ONE_THREAD_RUNTIME and got["delivered"]
    workers = _workers(got["threads"])
    # every runtime handed over to app's single worker (blocking-pool threads are
    # named after the runtime too; none of rx, tx, acc or net may appear)
    assert set(workers) == {"app"}, got["threads"]
    # Zenoh's defaults, for contrast: the probe does see other runtimes' workers
    dflt = "(app: (worker_threads: 1), rx: (worker_threads: 2))"
    other = _probe(dflt)
    assert other["delivered"] and {"app", "rx", "tx"} <= set(_workers(other["threads"]))


def test_the_users_zenoh_runtime_wins_and_a_router_keeps_zenohs_threads():
    mine = "(rx: (worker_threads: 1))"
    assert _probe(mine)["env"] == mine
    assert _probe(None, "-m", "router")["env"] is None
    assert _probe(None, "--cfg", 'mode:"router"')["env"] is None

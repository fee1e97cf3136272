"""The distributed runtime under real time: agent processes over Zenoh.

- A fleet of N agent processes (plus the world) at 20 Hz in real time
  (``zfleet run --speed 1``): deadline misses, age of information, CPU and
  resident memory per agent process (sampled from /proc).
- Pushing N up to find the largest fleet this machine holds without misses.
- Latency of one state message at 20 Hz: agent → world (decode, gate, link
  model) → agent, against the raw Zenoh floor measured the same way
  (publisher → subscriber, same sessions, same payload size).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.support.gen import random_crossing

NAME = "runtime"
_ROOT = Path(__file__).resolve().parent.parent
_TICK = os.sysconf("SC_CLK_TCK")


# ---------------------------------------------------------------- scenario files
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(d: dict) -> str:
    """Enough TOML for a scenario dict (tables and arrays of tables)."""
    lines = []
    for k, v in d.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and v
                                               and not isinstance(v[0], dict)):
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if vv is not None]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()
                          if vv is not None]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- process sampling
def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, ValueError, IndexError):
                pass
    return out


def _sample(pid: int) -> tuple[float, int, str] | None:
    """(cpu seconds, rss bytes, cmdline) of a live process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        cpu = (int(stat[11]) + int(stat[12])) / _TICK
        rss = int(stat[21]) * os.sysconf("SC_PAGE_SIZE")
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        return cpu, rss, cmd
    except (OSError, ValueError, IndexError):
        return None


def fleet(n: int, duration: float, seed: int = 3, profile: bool = False) -> dict:
    """Run n agent processes in real time; returns the figures."""
    sc = random_crossing(seed, n=n, duration=duration, control_period=0.05)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.toml"
        path.write_text(to_toml(sc.to_dict()))
        out = Path(tmp) / "out"
        env = dict(os.environ)
        if profile:
            env["ZFLEET_PROFILE_DIR"] = tmp
        p = subprocess.Popen([sys.executable, "-m", "world.cli", "run", str(path), "--speed",
                              "1", "--no-plots", "--out", str(out)], cwd=_ROOT, env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        samples: dict[int, tuple[float, int, str]] = {}
        first: dict[int, tuple[float, float]] = {}
        while p.poll() is None:
            time.sleep(1.0)
            for c in _children(p.pid):
                s = _sample(c)
                if s is None:
                    continue
                samples[c] = s
                first.setdefault(c, (time.monotonic(), s[0]))
        _, err = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f"zfleet run failed: {err[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
        hot = _profile(Path(tmp)) if profile else []
    agents = [(pid, s) for pid, s in samples.items() if " -m agent " in s[2]]
    worlds = [(pid, s) for pid, s in samples.items() if " -m world " in s[2]]
    wall = summary["runtime"]["wall_time"]
    cpu_agent = [s[0] / wall for _, s in agents]
    rss_agent = [s[1] for _, s in agents]
    steps = summary["runtime"]["control_steps"] + summary["runtime"]["deadline_misses"]
    return {
        "n": n, "duration": duration, "wall": wall,
        "miss_pct": 100.0 * summary["runtime"]["deadline_misses"] / max(steps, 1),
        "agent_misses": summary.get("agent_deadline_misses", 0),
        "age_p50": summary["messages"]["age_p50"], "age_p99": summary["messages"]["age_p99"],
        "cpu_agent": statistics.mean(cpu_agent) if cpu_agent else float("nan"),
        "rss_agent_mib": statistics.mean(rss_agent) / 2**20 if rss_agent else float("nan"),
        "cpu_world": worlds[0][1][0] / wall if worlds else float("nan"),
        "rss_world_mib": worlds[0][1][1] / 2**20 if worlds else float("nan"),
        "collisions": summary["collisions"], "converged": summary["converged"],
        "agents": summary["agents"]["A"], "hot": hot,
    }


def _profile(folder: Path, top: int = 12) -> list[tuple[str, float]]:
    """Own time per function, summed over every agent's profile, as % of the total."""
    import pstats

    st = None
    for f in sorted(folder.glob("*.prof")):
        try:
            one = pstats.Stats(str(f))
        except (EOFError, ValueError, TypeError, OSError):
            # A process stopped while writing its profile (SIGKILL after the grace
            # period): leave it out rather than lose the whole benchmark.
            print(f"[bench] runtime: unreadable profile {f.name}, left out", file=sys.stderr)
            continue
        if st is None:
            st = one
        else:
            st.add(one)
    if st is None:
        return []
    total = sum(v[2] for v in st.stats.values()) or 1.0
    rows = sorted(((f"{Path(k[0]).name}:{k[1]}({k[2]})", v[2]) for k, v in st.stats.items()),
                  key=lambda r: -r[1])
    return [(name, 100.0 * t / total) for name, t in rows[:top]]


# ---------------------------------------------------------------- latency
async def _latency(relay: bool, n_msgs: int, rate: float) -> list[float]:
    import zenoh

    from agent.net import LatestBridge, QueueBridge
    from protocol import wire

    def conf(listen=None, connect=None):
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("scouting/multicast/enabled", "false")
        # the product's queue (agent/net.py DEFAULT_OVERRIDES), so both paths get it
        c.insert_json5("transport/link/tx/queue/size/real_time", "16")
        if listen:
            c.insert_json5("listen/endpoints", json.dumps([listen]))
        if connect:
            c.insert_json5("connect/endpoints", json.dumps([connect]))
        return c

    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    loop = asyncio.get_running_loop()
    lat: list[float] = []
    hub = zenoh.open(conf(listen=ep))  # the world's session (or just a peer for the floor)
    a = zenoh.open(conf(connect=ep))
    b = zenoh.open(conf(connect=ep))
    fleet_name = "bench"
    tx = wire.tx_key(fleet_name, 0, 0, "a01")
    rx = wire.rx_key(fleet_name, "a02", 0, 0, "a01")
    gate = wire.Gate(wire.State, rate=1e6, burst=1e6)
    rx_pub = hub.declare_publisher(rx, express=True)

    def on_tx(batch):
        for key, payload in batch:
            msg = gate.admit(key, payload, 0.0)
            if msg is not None:
                rx_pub.put(payload)

    def on_rx(key, payload):
        msg = wire.decode(payload, wire.State)
        lat.append(time.perf_counter() - msg.t)

    subs = []
    if relay:
        txb = QueueBridge(loop, on_tx)
        subs.append(hub.declare_subscriber(wire.tx_sub_key(fleet_name), txb.callback))
        rxb = LatestBridge(loop, on_rx)
        subs.append(b.declare_subscriber(rx, rxb.callback))
        pub = a.declare_publisher(tx, express=True)
    else:
        rxb = LatestBridge(loop, on_rx)
        subs.append(b.declare_subscriber(tx, rxb.callback))
        pub = a.declare_publisher(tx, express=True)
    await asyncio.sleep(0.5)
    for k in range(n_msgs):
        st = wire.State("a01", 1, k + 1, time.perf_counter(), 0.0, 0.0, 0.0, 0.5, 0.0, False,
                        False, False)
        pub.put(wire.encode(st))
        await asyncio.sleep(1.0 / rate)
    await asyncio.sleep(0.3)
    for s in subs:
        s.undeclare()
    for s in (a, b, hub):
        s.close()
    return lat


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def _num(v: float, fmt: str, unit: str) -> str:
    """A figure with its unit, or "—" where it was not measured (the world process was
    not among the children sampled while the run lasted)."""
    return "—" if math.isnan(v) else f"{v:{fmt}}{unit}"


def run(quick: bool = False) -> str:
    dur = 10.0 if quick else 30.0
    lines = ["### A fleet in real time (20 Hz, `zfleet run --speed 1`)", "",
             "| agents | wall (s) | deadline misses | age p50 / p99 (s) | CPU per agent | "
             "RSS per agent | world CPU / RSS | collisions | arrived |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    sizes = [20] if quick else [20, 30, 40, 50]
    results = []
    for n in sizes:
        print(f"  fleet n={n} {dur:g} s ...", file=sys.stderr, flush=True)
        r = fleet(n, dur if n == 20 else min(dur, 20.0), profile=(n == 20))
        results.append(r)
        lines.append(
            f"| {r['n']} | {r['wall']:.1f} | {r['miss_pct']:.2f} % | {r['age_p50']:.3f} / "
            f"{r['age_p99']:.3f} | {100 * r['cpu_agent']:.1f} % of a core | "
            f"{r['rss_agent_mib']:.0f} MiB | {_num(100 * r['cpu_world'], '.0f', ' %')} / "
            f"{_num(r['rss_world_mib'], '.0f', ' MiB')} | {r['collisions']} | "
            f"{r['converged']}/{r['agents']} |")
    ok = [r["n"] for r in results if r["miss_pct"] < 0.1]
    hot = results[0]["hot"]
    if hot:
        lines += ["", "Where an agent process's time goes (own time, all 20 agents' cProfile "
                  "summed; note the waits of the asyncio loop count as `select`):", "",
                  "| function | share |", "|---|---:|"]
        lines += [f"| `{name}` | {pct:.1f} % |" for name, pct in hot]
    lines += ["", "Targets: deadline misses < 0.1 % and age of information p99 < 2 control "
              "periods (0.1 s) at 20 agents. "
              "Largest fleet measured without misses (< 0.1 %): "
              + (f"{max(ok)} agent processes." if ok else
                 "none of these (every size measured missed more)."), ""]
    n_msgs = 100 if quick else 400
    print("  latency ...", file=sys.stderr, flush=True)
    raw = asyncio.run(_latency(False, n_msgs, 20.0))
    rel = asyncio.run(_latency(True, n_msgs, 20.0))
    lines += ["### One state message at 20 Hz, agent → world → agent", "",
              "| path | messages | p50 (ms) | p99 (ms) |", "|---|---:|---:|---:|",
              f"| raw Zenoh floor: publisher → subscriber (same sessions, same bytes) | "
              f"{len(raw)} | {1e3 * _pct(raw, 0.5):.2f} | {1e3 * _pct(raw, 0.99):.2f} |",
              f"| zfleet: agent → world (bridge, decode, gate) → agent (bridge, decode) | "
              f"{len(rel)} | {1e3 * _pct(rel, 0.5):.2f} | {1e3 * _pct(rel, 0.99):.2f} |", ""]
    return "\n".join(lines)

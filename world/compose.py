"""``zfleet compose``: a docker compose project for one scenario, and ``zfleet
health``, the probe its health checks run.

``zfleet compose SCENARIO --out DIR`` writes

- ``DIR/docker-compose.yml``: one ``eclipse/zenoh`` router, one world service
  and one service per class-A agent (class-B agents are simulated by the world
  and get none), each a Zenoh client with an explicit ``connect`` endpoint to
  the router, multicast off, a restart policy and a health check;
- ``DIR/zenoh/{router,world,agent}.json5``: the Zenoh configs, the same text as
  ``deploy/zenoh/`` (this module is installed; ``deploy/`` is not);
- ``DIR/scenarios/<file>.toml``: a copy of the scenario, mounted read-only.

The services are generated rather than scaled with ``deploy: replicas``
because compose has no replica index (docker/compose#9153) and every agent
needs its own id from the scenario. The YAML is written by a small emitter of
our own (PyYAML is not a dependency); it uses block style, anchors and
``x-`` extension blocks so the file reads like a hand-written one.

``zfleet health`` opens a short-lived Zenoh session and asks the router for the
process's liveliness token (``<fleet>/@v1/alive/<id>`` or
``<fleet>/@v1/world/alive``): healthy means "running and reachable through the
router", which is what the fleet needs, not merely "the PID exists".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import sys
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from protocol.scenario import Scenario, load_scenario

# The router image matching the eclipse-zenoh Python package (1.10.2): same
# protocol line as the sessions it serves.
ROUTER_IMAGE = "eclipse/zenoh:1.10.2"
IMAGE = "zfleet:latest"  # deploy/Dockerfile: docker build -f deploy/Dockerfile -t zfleet .
ROUTER_SERVICE = "router"
ZENOH_PORT = 7447
ROUTER_ENDPOINT = f"tcp/{ROUTER_SERVICE}:{ZENOH_PORT}"
# zenohd's REST API, bound to the container's loopback: only the health check
# uses it, and REST can also publish, so it is not offered to the network.
ROUTER_REST = "127.0.0.1:8000"
CONFIG_DIR = "/etc/zenoh"
SCENARIO_DIR = "/scenarios"
RUNS_DIR = "/runs"
# Containers start in any order and images may be slow to start: give the world
# and the agents time to find each other (the defaults, 30 s, suit one host).
START_TIMEOUT = 120
# Per network namespace (Linux 4.15 or so on), so a container sets it for itself
# without touching its host. Zenoh's links are TCP and our streams small and periodic
# (thin): without it a lost segment's retransmission timeout doubles each time. Under
# 20 % loss it halved the messages held over 1 s and kept streams out of the longest
# backoffs (31 s once without it; docs/multihost.md, "Thin-stream TCP"). tcp_rto_max_ms
# would cap the rest at 1 s, but only Linux 6.15 and later know it, and an unknown
# sysctl stops the container from starting.
THIN_TCP = {"net.ipv4.tcp_thin_linear_timeouts": 1}

# ---------------------------------------------------------------- Zenoh configs
# The REAL_TIME queue, the same in the router's and the clients' transport/link/tx.
_TX_QUEUE = """\
        queue: {
          size: {
            /// Every zfleet message is REAL_TIME and express. With Zenoh's
            /// default of 2 batches for that priority, the burst of observations
            /// and relayed states at each period start outran the link's TX task
            /// and DROP congestion control (1 ms wait) dropped some: 0.2-0.7 % of
            /// periods lost their observation at 20 agents on 2 cores. 16 is the
            /// maximum.
            real_time: 16,
          },
        },
"""

# Only the keys we override, each with a why; deploy/zenoh/*.json5 hold the same
# text (a test keeps them identical).
ROUTER_JSON5 = """\
/// zfleet: the Zenoh router of one site (zenohd in the eclipse/zenoh image, or
/// `python -m deploy.router -c deploy/zenoh/router.json5`). Only the keys we
/// change from Zenoh's DEFAULT_CONFIG.json5 are here; every other key keeps its
/// default. Written by `zfleet compose` too: keep the two copies identical.
{
  /// A router: the world and every agent are clients of it, so all traffic
  /// crosses one process, where TLS, authentication and access control apply
  /// (docs/secure.md).
  mode: "router",
  listen: {
    /// Every interface, IPv4 and IPv6, on Zenoh's standard port: the site's
    /// clients, other sites' routers and host tools all connect here.
    endpoints: ["tcp/[::]:7447"],
  },
  scouting: {
    multicast: {
      /// Off on purpose: multicast does not cross docker bridge networks, most
      /// clouds or CI runners, and nothing here relies on discovery; every
      /// session names its router with an explicit `connect` endpoint.
      enabled: false,
    },
  },
  timestamping: {
    /// Stamp each routed sample that has no timestamp with the router's HLC
    /// (zenohd's default, pinned here): recording tools and zenoh.ext's
    /// advanced subscribers order samples by it.
    enabled: { router: true, peer: false, client: false },
  },
  transport: {
    link: {
      tx: {
        /// 3 s lease, 4 keep-alives per lease, as on the clients: a client
        /// sees a dead router (and so the world's and agents' liveliness
        /// tokens go) within ~3 s instead of the default 10 s.
        lease: 3000,
        keep_alive: 4,
""" + _TX_QUEUE + """      },
      rx: {
        /// Our messages are at most a few kB; refuse anything far larger at
        /// the link (the default is 1 GiB) before it is routed to anyone.
        max_message_size: 65536,
      },
    },
  },
}
"""

_CLIENT_BODY = """\
{
  /// A client: one session to the router, no direct links between agents. The
  /// world relays every agent-to-agent message anyway (it plays the radio
  /// channel), and a router is where access control can be enforced.
  mode: "client",
  connect: {
    /// The router by its compose service name; on other hosts use
    /// `-e tcp/<router host>:7447`, which replaces this list.
    endpoints: ["tcp/router:7447"],
    /// Wait up to 30 s for the router at start-up, then fail loudly (exit 1,
    /// and the restart policy tries again) rather than hang.
    timeout_ms: 30000,
    /// A lost router does not end the process: the session keeps re-dialling
    /// with the retry back-off below and resumes when the router is back.
    exit_on_failure: false,
    retry: {
      /// Re-dial after 0.5 s, then 1, 2, 4 s (capped): a restarted router is
      /// found again within a few seconds.
      period_init_ms: 500,
      period_max_ms: 4000,
      period_increase_factor: 2,
    },
  },
  scouting: {
    multicast: {
      /// Off on purpose: multicast does not cross docker bridge networks, most
      /// clouds or CI runners; the router is named explicitly above.
      enabled: false,
    },
  },
  transport: {
    link: {
      tx: {
        /// 3 s lease, 4 keep-alives per lease: the router declares a paused or
        /// cut-off process dead (its liveliness token goes) within ~3 s
        /// instead of the default 10 s.
        lease: 3000,
        keep_alive: 4,
""" + _TX_QUEUE + """      },
      rx: {
        /// Our messages are at most a few kB; refuse anything far larger at
        /// the link (the default is 1 GiB), as agent/net.py does by default.
        max_message_size: 65536,
      },
    },
  },
}
"""

WORLD_JSON5 = """\
/// zfleet: the Zenoh session of the world process (`zfleet world -c
/// /etc/zenoh/world.json5`), a client of the site's router. Only the keys we
/// change from Zenoh's DEFAULT_CONFIG.json5 are here. Written by `zfleet
/// compose` too: keep the two copies identical.
""" + _CLIENT_BODY

AGENT_JSON5 = """\
/// zfleet: the Zenoh session of one agent process (`zfleet agent -c
/// /etc/zenoh/agent.json5`, its id from $AGENT_ID), a client of the site's
/// router. Only the keys we change from Zenoh's DEFAULT_CONFIG.json5 are here.
/// Written by `zfleet compose` too: keep the two copies identical.
""" + _CLIENT_BODY

CONFIGS = {"router.json5": ROUTER_JSON5, "world.json5": WORLD_JSON5,
           "agent.json5": AGENT_JSON5}


# ------------------------------------------------------------------ YAML emitter
class Comment:
    """A ``# ...`` line, used as a mapping key (its value is ignored)."""

    __slots__ = ("text",)

    def __init__(self, text: str) -> None:
        self.text = text


class Anchored(dict):
    """A mapping written with an anchor: ``key: &name``."""

    def __init__(self, name: str, items: Mapping[Any, Any]) -> None:
        super().__init__(items)
        self.anchor = name


class Alias(str):
    """A reference to an anchor: ``*name`` (as a value, or after ``<<:``)."""


MERGE = "<<"  # YAML merge key, understood by docker compose
_PLAIN_KEY = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
# Plain (unquoted) mapping values: nothing YAML could read as another type or
# as syntax; anything else is written as a JSON string (valid YAML).
# (A leading "." only before "/" or ".": ".5" and ".inf" are numbers.)
_PLAIN_VALUE = re.compile(r"(?:[A-Za-z_/]|\.[./])[A-Za-z0-9_./:@*+-]*(?<!:)|[0-9]+(ms|s|m|h)")
# Words YAML 1.1 (still read by some tools) takes for booleans or null.
_RESERVED = {"y", "n", "yes", "no", "on", "off", "true", "false", "null", "~"}
_WIDTH = 100


def _scalar(v: Any, plain: bool = True) -> str:
    """One scalar; strings plain only where ``plain`` (block mapping values)."""
    if isinstance(v, Alias):
        return f"*{v}"
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} to YAML here")
        return repr(v)
    if isinstance(v, str):
        if plain and _PLAIN_VALUE.fullmatch(v) and v.lower() not in _RESERVED:
            return v
        return json.dumps(v)  # a JSON string is a valid YAML double-quoted scalar
    raise TypeError(f"cannot write {type(v).__name__} to YAML here")


def _key(k: str) -> str:
    if k == MERGE:
        return k
    if _PLAIN_KEY.fullmatch(k) and k.lower() not in _RESERVED:
        return k
    return json.dumps(k)


def _flow(head: str, items: Sequence[Any]) -> list[str]:
    """``head [a, b, ...]``; when that does not fit in _WIDTH columns it is wrapped
    (a flow sequence may span lines), aligned under the first item, and never
    between an option and its value (``"--set", "k=v"`` stay on one line)."""
    parts = [_scalar(x, plain=False) for x in items]
    if not parts:
        return [f"{head} []"]
    groups: list[list[str]] = []
    for x, part in zip(items, parts, strict=True):
        is_opt = isinstance(x, str) and x.startswith("-")
        if groups and not is_opt and len(groups[-1]) == 1 and groups[-1][0].startswith('"-'):
            groups[-1].append(part)  # the value of the option before it
        else:
            groups.append([part])
    lines, line = [], f"{head} ["
    cont = " " * len(line)
    for i, g in enumerate(groups):
        piece = ", ".join(g) + ("]" if i == len(groups) - 1 else ",")
        if not line.endswith("[") and len(line) + 1 + len(piece) > _WIDTH:
            lines.append(line)
            line = cont + piece
        else:
            line += ("" if line.endswith("[") else " ") + piece
    lines.append(line)
    return lines


def _emit(obj: Mapping[Any, Any], indent: int, out: list[str]) -> None:
    pad = " " * indent
    for k, v in obj.items():
        if isinstance(k, Comment):
            out.extend(f"{pad}# {line}".rstrip() for line in k.text.splitlines())
            continue
        head = f"{pad}{_key(k)}:"
        if isinstance(v, Mapping):
            anchor = f" &{v.anchor}" if isinstance(v, Anchored) else ""
            if not v:
                out.append(f"{head}{anchor} {{}}")
            else:
                out.append(head + anchor)
                _emit(v, indent + 2, out)
        elif isinstance(v, list | tuple):
            if any(isinstance(x, Mapping | list | tuple) for x in v):
                raise TypeError(f"{k}: only lists of scalars are supported")
            out.extend(_flow(head, v))
        else:
            out.append(f"{head} {_scalar(v)}")


def dump_yaml(doc: Mapping[Any, Any], header: str = "") -> str:
    """Block-style YAML for nested mappings and lists of scalars, with anchors,
    aliases, merge keys and comments; a blank line before each top-level entry
    (a top-level comment stays with the entry after it)."""
    out = [f"# {line}".rstrip() for line in header.splitlines()]
    after_comment = False
    for k, v in doc.items():
        if out and not after_comment:
            out.append("")
        _emit({k: v}, 0, out)
        after_comment = isinstance(k, Comment)
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------- compose
def _safe(name: str) -> str:
    """A compose project name / folder name: lower-case letters, digits, - and _."""
    s = re.sub(r"[^a-z0-9_-]+", "-", name.lower()).strip("-_")
    return s or "scenario"


def _safe_file(name: str) -> str:
    """A file name that needs no quoting in a path or a volume spec."""
    s = re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.")
    return s or "scenario"


def _dollar(s: str) -> str:
    """Compose interpolates ``$``: a user's value must reach the process as typed."""
    return s.replace("$", "$$")


def scenario_text(sc: Scenario) -> tuple[str, bytes]:
    """The file name to use in the project and the bytes of the scenario's source."""
    if sc.source.startswith("bundled:"):
        name = sc.source.removeprefix("bundled:")
        blob = resources.files("protocol").joinpath("scenarios", f"{name}.toml").read_bytes()
        return f"{_safe_file(name)}.toml", blob
    path = Path(sc.source)
    return f"{_safe_file(path.stem)}.toml", path.read_bytes()


def build_compose(sc: Scenario, scenario_file: str, *, overrides: Sequence[str] = (),
                  image: str = IMAGE, router_image: str = ROUTER_IMAGE, speed: float = 1.0,
                  lockstep: bool = False) -> dict[Any, Any]:
    """The compose document (plain data plus anchors) for a validated scenario."""
    in_container = f"{SCENARIO_DIR}/{scenario_file}"
    sets: list[str] = []
    for o in overrides:
        sets += ["--set", _dollar(o)]
    timing = ["--speed", repr(float(speed))] if speed != 1.0 else []
    scenario_vol = f"./scenarios/{scenario_file}:{in_container}:ro"
    # The scenario for the agents' positional default; the fleet for `zfleet health`.
    env = {"ZFLEET_SCENARIO": in_container, "ZFLEET_FLEET": sc.net.fleet}

    common = Anchored("zfleet-service", {
        Comment("Shared by the world and every agent: the project image; docker-init as\n"
                "PID 1 reaps children and forwards SIGTERM (docker stop), which our\n"
                "processes handle by undeclaring and writing their outputs."): None,
        "image": image,
        **({Comment("Built locally (docs/deploy.md), never pulled: a missing image is an error\n"
                    "that says so, not a pull attempt."): None, "pull_policy": "never"}
           if image == IMAGE else {}),
        "init": True,
        "stop_grace_period": "15s",
        Comment("Thin-stream TCP: no doubling of the retransmission timeout for a\n"
                "lost segment of a small periodic stream (docs/deploy.md)."): None,
        "sysctls": dict(THIN_TCP),
        "depends_on": {ROUTER_SERVICE: {"condition": "service_healthy"}},
    })
    probe = {"interval": "30s", "timeout": "10s", "retries": 3, "start_period": "30s"}
    agent = Anchored("agent", {
        MERGE: Alias("zfleet-service"),
        Comment("A crashed agent, or one that found no world within --world-timeout\n"
                "(exit 1), is started again; one that ends with the run (exit 0) is not."): None,
        "restart": "on-failure:10",
        "volumes": [scenario_vol, f"./zenoh/agent.json5:{CONFIG_DIR}/agent.json5:ro"],
        "depends_on": {ROUTER_SERVICE: {"condition": "service_healthy"},
                       "world": {"condition": "service_started"}},
        Comment("Healthy = its liveliness token is visible through the router."): None,
        "healthcheck": {"test": ["CMD", "zfleet", "health", "-c", f"{CONFIG_DIR}/agent.json5"],
                        **probe},
    })

    services: dict[Any, Any] = {
        ROUTER_SERVICE: {
            Comment(f"The Zenoh router every session connects to ({ROUTER_ENDPOINT})."): None,
            "image": router_image,
            "init": True,
            "restart": "unless-stopped",
            "sysctls": dict(THIN_TCP),
            "command": ["-c", f"{CONFIG_DIR}/router.json5", "--rest-http-port", ROUTER_REST],
            "environment": {"RUST_LOG": "${RUST_LOG:-info}"},
            "volumes": [f"./zenoh/router.json5:{CONFIG_DIR}/router.json5:ro"],
            Comment("Host tools (and, re-bound, other sites' routers: docs/deploy.md) reach it\n"
                    "here; loopback only by default."): None,
            "ports": [f"127.0.0.1:${{ZENOH_PORT:-{ZENOH_PORT}}}:{ZENOH_PORT}"],
            Comment("Healthy = its REST API answers an admin-space query (busybox wget)."): None,
            "healthcheck": {
                "test": ["CMD", "wget", "-q", "-O", "/dev/null",
                         f"http://{ROUTER_REST}/@/*/router"],
                "interval": "3s", "timeout": "3s", "retries": 20, "start_period": "5s"},
        },
        "world": {
            MERGE: Alias("zfleet-service"),
            Comment("-e names the router again: without -l/-e the world adds a default\n"
                    "listener of its own. A failed start (no agents in time) is retried."): None,
            "command": ["world", in_container, "-c", f"{CONFIG_DIR}/world.json5",
                        "-e", ROUTER_ENDPOINT, "--out", f"{RUNS_DIR}/{_safe(sc.name)}",
                        "--start-timeout", str(START_TIMEOUT), *timing,
                        *(["--lockstep"] if lockstep else []), *sets],
            "restart": "on-failure:3",
            "environment": dict(env),
            "volumes": [scenario_vol, f"./zenoh/world.json5:{CONFIG_DIR}/world.json5:ro",
                        f"runs:{RUNS_DIR}"],
            "healthcheck": {"test": ["CMD", "zfleet", "health", "--world",
                                     "-c", f"{CONFIG_DIR}/world.json5"], **probe},
        },
    }
    for a in sc.class_a:
        services[f"agent-{a.id}"] = {
            MERGE: Alias("agent"),
            "command": ["agent", in_container, "-c", f"{CONFIG_DIR}/agent.json5",
                        "--world-timeout", str(START_TIMEOUT), *timing, *sets],
            "environment": {"AGENT_ID": a.id, **env},
        }

    return {
        "name": f"zfleet-{_safe(sc.name)}",
        "x-zfleet-service": common,
        "x-agent": agent,
        "services": services,
        Comment(f"The world's outputs (summary.json, plots, trajectories) under {RUNS_DIR}/:\n"
                f"docker compose cp world:{RUNS_DIR} ./runs"): None,
        "volumes": {"runs": {}},
    }


def write_project(sc: Scenario, out: Path, *, overrides: Sequence[str] = (),
                  image: str = IMAGE, router_image: str = ROUTER_IMAGE, speed: float = 1.0,
                  lockstep: bool = False, command: str = "") -> list[Path]:
    """Write the compose project for ``sc`` into ``out``; returns the files written."""
    file_name, blob = scenario_text(sc)
    doc = build_compose(sc, file_name, overrides=overrides, image=image,
                        router_image=router_image, speed=speed, lockstep=lockstep)
    n_a, n_b = len(sc.class_a), len(sc.class_b)
    header = (f"Generated by zfleet compose for scenario {sc.name!r}: {n_a} class-A agent\n"
              f"services (class-B agents, {n_b} here, have none: the world simulates them).\n"
              "Command:\n"
              f"  {command or 'zfleet compose'}\n"
              f"Build the image first: docker build -f deploy/Dockerfile -t {image} .\n"
              "Then, in this folder: docker compose up\n"
              "Regenerate it with that command rather than editing it (docs/deploy.md).")
    written = []
    (out / "zenoh").mkdir(parents=True, exist_ok=True)
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    for name, text in CONFIGS.items():
        p = out / "zenoh" / name
        p.write_text(text)
        written.append(p)
    p = out / "scenarios" / file_name
    p.write_bytes(blob)
    written.append(p)
    p = out / "docker-compose.yml"
    p.write_text(dump_yaml(doc, header))
    written.append(p)
    return written


def cmd_compose(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario, args.overrides)  # ScenarioError → exit 2 in main()
    argv = ["zfleet", "compose", *([args.scenario] if args.scenario else []), "--out",
            str(args.out)]
    for o in args.overrides:
        argv += ["--set", o]
    if args.image != IMAGE:
        argv += ["--image", args.image]
    if args.router_image != ROUTER_IMAGE:
        argv += ["--router-image", args.router_image]
    if args.speed != 1.0:
        argv += ["--speed", repr(args.speed)]
    if args.lockstep:
        argv.append("--lockstep")
    command = shlex.join(argv)
    from world.cli import prepare_out

    bad = prepare_out(args.out)
    if bad:
        print(f"error: --out {args.out}: {bad}", file=sys.stderr)
        return 2
    try:
        written = write_project(sc, args.out, overrides=args.overrides, image=args.image,
                                router_image=args.router_image, speed=args.speed,
                                lockstep=args.lockstep, command=command)
    except OSError as e:  # a file where a folder goes, or the reverse, in --out
        print(f"error: --out {args.out}: cannot write the project: {e}", file=sys.stderr)
        return 2
    for p in written:
        print(f"wrote {p}")
    print(f"{sc.name}: 1 router ({args.router_image}), 1 world, {len(sc.class_a)} agent "
          f"services; start with: docker compose -f {args.out / 'docker-compose.yml'} up")
    return 0


# ---------------------------------------------------------------------- health
def cmd_health(args: argparse.Namespace) -> int:
    """Exit 0 if the process's liveliness token is visible, 1 if not, 2 on bad input."""
    import zenoh

    from agent.net import config_from_args, one_host_default, zenoh_reason
    from protocol import wire

    if not args.world and not args.id:
        print("error: --id: required (or set AGENT_ID), or --world", file=sys.stderr)
        return 2
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        print("error: --timeout: must be > 0", file=sys.stderr)
        return 2
    try:
        key = (wire.world_alive_key(args.fleet) if args.world
               else wire.alive_key(args.fleet, args.id))
        one_host_default(args, listen=False)
        conf = config_from_args(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    # A probe must answer within its own budget, not the config's 30 s for the router.
    try:
        conf.insert_json5("connect/timeout_ms", str(int(args.timeout * 1000)))
    except zenoh.ZError as e:
        print(f"error: --timeout {args.timeout:g}: {zenoh_reason(e)}", file=sys.stderr)
        return 2
    try:
        with zenoh.open(conf) as session:
            found = any(r.ok is not None
                        for r in session.liveliness().get(key, timeout=args.timeout))
    except zenoh.ZError as e:
        print(f"unhealthy: {zenoh_reason(e)}", file=sys.stderr)
        return 1
    if not found:
        print(f"unhealthy: no liveliness token {key}", file=sys.stderr)
        return 1
    print(f"healthy: {key}")
    return 0


# ------------------------------------------------------------------------- CLI
def add_command(sub: Any) -> None:
    """Register ``compose`` and ``health`` on the zfleet command line."""
    from agent.net import add_zenoh_args, positive, speed_factor

    p = sub.add_parser("compose", help="write a docker compose project for a scenario")
    p.add_argument("scenario", nargs="?", default=None,
                   help="TOML file or bundled scenario name (default: paper-20-classB)")
    p.add_argument("--out", type=Path, required=True,
                   help="folder to write docker-compose.yml, zenoh/ and scenarios/ into")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field (passed to every process); repeatable")
    p.add_argument("--image", default=IMAGE, help=f"zfleet image (default {IMAGE})")
    p.add_argument("--router-image", default=ROUTER_IMAGE,
                   help=f"Zenoh router image (default {ROUTER_IMAGE})")
    p.add_argument("--speed", type=speed_factor, default=1.0,
                   help="simulated seconds per wall-clock second (default 1)")
    p.add_argument("--lockstep", action="store_true",
                   help="the world advances only when every agent has answered")
    p.set_defaults(func=cmd_compose)

    p = sub.add_parser("health", help="health probe: is this process's liveliness token seen?")
    p.add_argument("--id", default=os.environ.get("AGENT_ID"),
                   help="agent id to look for (default: $AGENT_ID)")
    p.add_argument("--world", action="store_true", help="look for the world process instead")
    p.add_argument("--fleet", default=os.environ.get("ZFLEET_FLEET", "zfleet"),
                   help="the scenario's net.fleet (default: $ZFLEET_FLEET, else zfleet)")
    p.add_argument("--timeout", type=positive, default=5.0,
                   help="seconds to wait for the router and for the answer (default 5)")
    add_zenoh_args(p)
    p.set_defaults(func=cmd_health)

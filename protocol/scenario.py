"""Scenario files: the TOML schema of interfaces.md §2, its validation, and the
bundled scenarios.

This module owns everything between a scenario file (or a bundled name) plus
`--set KEY=VALUE` overrides and a frozen, fully validated `Scenario`. Nothing
downstream re-checks a scenario: the simulator, the world and the agents may
rely on every invariant listed in `parse_scenario`.

Validation never stops at the first problem: every problem is collected as
(field path, message), e.g. ``("agents[3].start", "...")``, so that
`zfleet validate` can print them all at once and exit 2.

Choices the spec leaves open (also stated where they are applied):
- A pairwise problem (two starts, two goals, two obstacle zones) is reported
  once, under the lower index of the pair, and its message names both.
- Checks that need the protocol parameters (distances against d_m, zones
  against ϱ, speeds against u_max, the cell side against R_c) are skipped when
  `[params]` itself is invalid: their verdicts would be noise.
- `name` may be omitted; it then defaults to the bundled name or the file's stem.
- `sim.seed` must be >= 0 (numpy's SeedSequence rejects negative seeds).
- A fault naming an unknown agent is not reported while some agent entry is
  itself broken (the id may be the broken one).
- In `--set` paths an all-digit segment of an array of tables is an index,
  never an agent id; an existing file wins over a bundled name.
"""

from __future__ import annotations

import copy
import difflib
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from protocol.params import Params, Robust
from protocol.wire import MAX_ANGLE, MAX_POS, MAX_RATE

__all__ = [
    "DEFAULT_SCENARIO",
    "FAULT_KINDS",
    "AgentSpec",
    "BurstConfig",
    "ChannelConfig",
    "Fault",
    "NetConfig",
    "Obstacle",
    "Scenario",
    "ScenarioError",
    "SimConfig",
    "advisories",
    "apply_overrides",
    "bundled_scenarios",
    "check_scenario",
    "load_scenario",
    "parse_scenario",
]

DEFAULT_SCENARIO = "paper-20-classB"

ID_PATTERN = re.compile(r"[a-z0-9_-]+")
FAULT_KINDS = ("kill", "pause", "resume", "restart", "partition", "heal", "degrade")
_KINDS_WITH_DURATION = ("pause", "partition", "degrade")

# Defaults needed while parsing: slots dataclasses keep no class-level defaults.
_DEFAULT_SPEED = 0.3  # m/s
_MAX_STEPS = 1e10  # integration steps of dt in one run, or in one control period
# Within a tenth of what the wire accepts (protocol.wire: an observation or state
# beyond it is rejected as absurd), so that a run has room to move.
_MAX_COORD = 0.1 * MAX_POS  # m, the largest |x| or |y| of a start, goal or obstacle
_MAX_HEADING = 0.1 * MAX_ANGLE  # rad, |theta| of a start or goal (the world wraps it)
_DEFAULT_BLEND = 0.02  # m

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


# ----------------------------------------------------------------------------
# The validated model
# ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Time base and outputs of a run."""

    dt: float = 0.01  # s, world integration step
    control_period: float = 0.05  # s, agent control period (an integer multiple of dt)
    duration: float = 150.0  # s, simulated time
    seed: int = 1  # seeds every random choice of the run (channel, faults)
    goal_tolerance: float = 0.1  # m, a class-A agent this close to its goal has converged
    record_every: float = 0.05  # s, trajectory sampling period of the output files


@dataclass(frozen=True, slots=True)
class BurstConfig:
    """Gilbert–Elliott two-state loss model, one chain per link."""

    p_good_bad: float  # 1, per message, P(good -> bad)
    p_bad_good: float  # 1, per message, P(bad -> good)
    loss_bad: float = 1.0  # 1, loss probability in the bad state
    loss_good: float = 0.0  # 1, loss probability in the good state


@dataclass(frozen=True, slots=True)
class ChannelConfig:
    """Link model the world applies to agent-to-agent messages."""

    delay: float = 0.0  # s, per link
    jitter: float = 0.0  # s, added uniformly in [0, jitter]
    loss: float = 0.0  # 1, Bernoulli loss probability per message per link
    burst: BurstConfig | None = None  # optional Gilbert–Elliott loss on top
    range: float | None = None  # m, radio range; None means params.R_c


@dataclass(frozen=True, slots=True)
class NetConfig:
    """Key-space layout (interfaces.md §5)."""

    fleet: str = "zfleet"  # key prefix, [a-z0-9_-]+
    cell: float = 0.0  # m, region cell side; 0 means R_c, otherwise >= R_c


@dataclass(frozen=True, slots=True)
class AgentSpec:
    """One agent. Class-B agents move with constant speed and turn rate."""

    id: str  # [a-z0-9_-]+, unique in the scenario
    cls: str  # "A" or "B" (TOML key `class`)
    start: Vec3  # m, m, rad
    goal: Vec3 | None = None  # m, m, rad; required for class A
    speed: float = _DEFAULT_SPEED  # m/s, class-B speed, also the bound u_o class-A agents assume
    turn_rate: float = 0.0  # rad/s, class-B only


@dataclass(frozen=True, slots=True)
class Obstacle:
    """Static circular obstacle (single-agent navigation, Section IV)."""

    center: Vec2  # m
    radius: float  # m, ϱ_o
    blend: float = _DEFAULT_BLEND  # m, ϱ_F − ϱ_Z, width of the blending zone


@dataclass(frozen=True, slots=True)
class Fault:
    """A scheduled fault injected by the world (or the process supervisor)."""

    at: float  # s, simulated time
    kind: str  # one of FAULT_KINDS
    targets: tuple[str, ...]  # class-A agent ids
    duration: float | None = None  # s, pause / partition / degrade only
    channel: dict[str, Any] | None = None  # degrade only: [channel] keys to replace


@dataclass(frozen=True, slots=True)
class Scenario:
    """A validated scenario; build it with `parse_scenario` or `load_scenario`."""

    name: str
    params: Params
    robust: Robust
    sim: SimConfig
    channel: ChannelConfig
    net: NetConfig
    agents: tuple[AgentSpec, ...]
    obstacles: tuple[Obstacle, ...]
    faults: tuple[Fault, ...]
    source: str  # file path or "bundled:<name>"

    @property
    def class_a(self) -> tuple[AgentSpec, ...]:
        return tuple(a for a in self.agents if a.cls == "A")

    @property
    def class_b(self) -> tuple[AgentSpec, ...]:
        return tuple(a for a in self.agents if a.cls == "B")

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario as plain data in the TOML layout.

        Every default is written out, so the result documents exactly what ran;
        `parse_scenario(s.to_dict(), s.source) == s`. Fields that are None are
        omitted (TOML has no null).
        """
        channel = _dataclass_dict(self.channel)
        if self.channel.burst is not None:
            channel["burst"] = _dataclass_dict(self.channel.burst)
        agents = []
        for a in self.agents:
            entry: dict[str, Any] = {"id": a.id, "class": a.cls, "start": list(a.start)}
            if a.goal is not None:
                entry["goal"] = list(a.goal)
            if a.cls == "B":
                entry["speed"] = a.speed
                entry["turn_rate"] = a.turn_rate
            agents.append(entry)
        faults = []
        for f in self.faults:
            entry = {"at": f.at, "kind": f.kind, "targets": list(f.targets)}
            if f.duration is not None:
                entry["duration"] = f.duration
            if f.channel is not None:
                entry["channel"] = copy.deepcopy(f.channel)
            faults.append(entry)
        return {
            "name": self.name,
            "params": _dataclass_dict(self.params),
            "robust": _dataclass_dict(self.robust),
            "sim": _dataclass_dict(self.sim),
            "channel": channel,
            "net": _dataclass_dict(self.net),
            "agents": agents,
            "obstacles": [
                {"center": list(o.center), "radius": o.radius, "blend": o.blend}
                for o in self.obstacles
            ],
            "faults": faults,
        }


def _dataclass_dict(obj: Any) -> dict[str, Any]:
    # Shallow on purpose: nested dataclasses are handled by the caller, and None
    # cannot be written to TOML.
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if v is not None and not hasattr(v, "__dataclass_fields__"):
            out[f.name] = v
    return out


class ScenarioError(Exception):
    """A scenario that cannot run; `problems` lists every reason as (path, message)."""

    def __init__(self, problems: Sequence[tuple[str, str]], source: str | None = None):
        self.problems: list[tuple[str, str]] = list(problems)
        self.source = source
        super().__init__(self.problems)

    def __str__(self) -> str:
        return "\n".join(f"{path}: {msg}" for path, msg in self.problems)


# ----------------------------------------------------------------------------
# Schema: the set of known keys, shared by validation and --set
# ----------------------------------------------------------------------------
# A dict is a table, None a value, and a one-element list an array of tables.

_BURST_SCHEMA: dict[str, Any] = {f.name: None for f in fields(BurstConfig)}
_CHANNEL_SCHEMA: dict[str, Any] = {
    f.name: (_BURST_SCHEMA if f.name == "burst" else None) for f in fields(ChannelConfig)
}
_AGENT_SCHEMA: dict[str, Any] = dict.fromkeys(
    ("id", "class", "start", "goal", "speed", "turn_rate"))  # `class`, not the field name `cls`
_OBSTACLE_SCHEMA: dict[str, Any] = {f.name: None for f in fields(Obstacle)}
_FAULT_SCHEMA: dict[str, Any] = {
    f.name: (_CHANNEL_SCHEMA if f.name == "channel" else None) for f in fields(Fault)
}
_SCHEMA: dict[str, Any] = {
    "name": None,
    "params": {f.name: None for f in fields(Params)},
    "robust": {f.name: None for f in fields(Robust)},
    "sim": {f.name: None for f in fields(SimConfig)},
    "channel": _CHANNEL_SCHEMA,
    "net": {f.name: None for f in fields(NetConfig)},
    "agents": [_AGENT_SCHEMA],
    "obstacles": [_OBSTACLE_SCHEMA],
    "faults": [_FAULT_SCHEMA],
}

Problems = list[tuple[str, str]]
_MISSING: Any = object()


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _unknown_key(key: str, known: Sequence[str]) -> str:
    close = difflib.get_close_matches(str(key), list(known), n=1, cutoff=0.6)
    if close:
        return f"unknown key {key!r} (did you mean {close[0]!r}?)"
    return f"unknown key {key!r}; known keys: {', '.join(known)}"


def _check_keys(table: Mapping[str, Any], known: Mapping[str, Any], path: str,
                out: Problems) -> None:
    for key in table:
        if key not in known:
            out.append((_join(path, key), _unknown_key(key, list(known))))


def _brief(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _show(v: Any) -> str:
    kinds = {bool: "boolean", int: "integer", float: "float", str: "string",
             list: "array", dict: "table"}
    return f"{_brief(v)} ({kinds.get(type(v), type(v).__name__)})"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: int | float) -> float | None:
    """float(v) when finite; TOML integers are unbounded, so float() may overflow."""
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _table(data: Mapping[str, Any], key: str, path: str, out: Problems) -> dict[str, Any] | None:
    """The sub-table `key` ({} when absent), or None when it is not a table."""
    v = data.get(key, {})
    if not isinstance(v, dict):
        out.append((_join(path, key), f"must be a table, got {_show(v)}"))
        return None
    return v


def _number(table: Mapping[str, Any], key: str, path: str, out: Problems,
            default: Any = _MISSING) -> float | None:
    """A finite float (ints accepted, booleans not); None after reporting a problem."""
    p = _join(path, key)
    if key not in table:
        if default is _MISSING:
            out.append((p, "is required"))
        return default if default is not _MISSING else None
    v = table[key]
    if not _is_number(v):
        out.append((p, f"must be a number, got {_show(v)}"))
        return None
    x = _finite(v)
    if x is None:
        out.append((p, f"must be finite, got {_brief(v)}"))
    return x


def _string(table: Mapping[str, Any], key: str, path: str, out: Problems,
            default: Any = _MISSING) -> str | None:
    p = _join(path, key)
    if key not in table:
        if default is _MISSING:
            out.append((p, "is required"))
        return default if default is not _MISSING else None
    v = table[key]
    if not isinstance(v, str):
        out.append((p, f"must be a string, got {_show(v)}"))
        return None
    return v


def _vector(table: Mapping[str, Any], key: str, path: str, out: Problems,
            lengths: tuple[int, ...], layout: str) -> tuple[float, ...] | None:
    """A list of finite numbers of one of the allowed lengths (absent: None, no problem)."""
    if key not in table:
        return None
    p = _join(path, key)
    v = table[key]
    if not isinstance(v, list) or len(v) not in lengths or not all(map(_is_number, v)):
        out.append((p, f"must be {layout}, got {_show(v)}"))
        return None
    xs = tuple(_finite(x) for x in v)
    if None in xs:
        out.append((p, f"must be finite numbers, got {_brief(v)}"))
        return None
    if not all(-_MAX_COORD <= c <= _MAX_COORD for c in xs[:2]):
        # (finite, but its squares overflow: distances came out inf in the safety record)
        out.append((p, f"must have x and y within ±{_MAX_COORD:.0e} m, got {_brief(v)}"))
        return None
    if len(xs) == 3 and not -_MAX_HEADING <= xs[2] <= _MAX_HEADING:
        out.append((p, f"must have theta within ±{_MAX_HEADING:.0e} rad, got {_brief(v)}"))
        return None
    return xs


def _at_least(value: float | None, lo: float, path: str, out: Problems, *,
              strict: bool = False) -> None:
    if value is None:
        return
    if value < lo or (strict and value == lo):
        out.append((path, f"must be {'>' if strict else '>='} {lo}, got {value}"))


def _probability(value: float | None, path: str, out: Problems) -> None:
    if value is not None and not 0.0 <= value <= 1.0:
        out.append((path, f"must be a probability in [0, 1], got {value}"))


# ----------------------------------------------------------------------------
# Section parsers
# ----------------------------------------------------------------------------


# Speeds whose defaults (0.5 m/s) must not exceed u_max: a file that sets only a lower
# u_max gets them at u_max instead of an error about fields it never wrote. Given
# explicitly, they are checked as written (Params.problems).
_CAPPED_BY_U_MAX = ("k_u", "yield_speed")
_PARAM_DEFAULTS = {f.name: f.default for f in fields(Params)}


def _speed_defaults(kwargs: dict[str, Any]) -> None:
    u_max = kwargs.get("u_max")
    if not (type(u_max) is float and 0.0 < u_max < math.inf):
        return  # absent (the defaults fit the default u_max) or invalid (reported)
    for name in _CAPPED_BY_U_MAX:
        if name not in kwargs and _PARAM_DEFAULTS[name] > u_max:
            kwargs[name] = u_max


def _from_dataclass(cls: type, raw: dict[str, Any], path: str, out: Problems) -> Any:
    """Params / Robust: unknown keys here, value checks by the class's own problems()."""
    known = {f.name: f for f in fields(cls)}
    _check_keys(raw, known, path, out)
    kwargs = {}
    for k, v in raw.items():
        if k not in known:
            continue
        # Ints are accepted for float fields; normalise so that equality and
        # to_dict() are stable. Booleans are left for problems() to reject.
        if type(known[k].default) is float and _is_number(v):
            x = _finite(v)
            if x is None and not isinstance(v, float):
                out.append((f"{path}.{k}", f"must be a finite number, got {_brief(v)}"))
                continue
            v = float(v) if x is not None else v
        kwargs[k] = v
    if cls is Params:
        _speed_defaults(kwargs)
    obj = cls(**kwargs)
    found = obj.problems()
    out.extend((f"{path}.{name}", msg) for name, msg in found)
    return None if found else obj


def _parse_sim(raw: dict[str, Any], out: Problems) -> SimConfig | None:
    n0 = len(out)
    _check_keys(raw, _SCHEMA["sim"], "sim", out)
    d = SimConfig()
    dt = _number(raw, "dt", "sim", out, d.dt)
    cp = _number(raw, "control_period", "sim", out, d.control_period)
    duration = _number(raw, "duration", "sim", out, d.duration)
    tol = _number(raw, "goal_tolerance", "sim", out, d.goal_tolerance)
    rec = _number(raw, "record_every", "sim", out, d.record_every)
    if "record_every" not in raw and type(dt) is float and dt > rec:
        rec = dt  # the default sampling, 0.05 s, is finer than a coarser dt can give
    seed = raw.get("seed", d.seed)
    if isinstance(seed, bool) or not isinstance(seed, int):
        out.append(("sim.seed", f"must be an integer, got {_show(seed)}"))
    elif seed < 0:
        out.append(("sim.seed", f"must be >= 0, got {seed}"))
    _at_least(dt, 0.0, "sim.dt", out, strict=True)
    _at_least(duration, 0.0, "sim.duration", out, strict=True)
    _at_least(tol, 0.0, "sim.goal_tolerance", out, strict=True)
    if dt is not None and dt > 0:
        if duration is not None and duration > 0 and not duration / dt <= _MAX_STEPS:
            # (a run that long never ends; 1e308 s overflowed the step count)
            out.append(("sim.duration", f"must be at most {_MAX_STEPS:.0e} steps of dt = {dt}, "
                                        f"got {_brief(duration)} s"))
        if cp is not None:
            if cp < dt:
                out.append(("sim.control_period", f"must be >= dt = {dt}, got {cp}"))
            elif duration is not None and duration > 0 and cp > duration:
                out.append(("sim.control_period",
                            f"must be <= sim.duration = {duration}, got {cp}"))
            elif not cp / dt <= _MAX_STEPS:
                out.append(("sim.control_period",
                            f"must be at most {_MAX_STEPS:.0e} steps of dt = {dt}, "
                            f"got {_brief(cp)}"))
            elif abs(cp - round(cp / dt) * dt) > 1e-9 * cp:
                # The world advances whole steps; a fractional ratio would make
                # the control instants drift against the integration grid.
                out.append(("sim.control_period",
                            f"must be an integer multiple of dt = {dt}, got {cp}"))
        if rec is not None and rec < dt:
            out.append(("sim.record_every", f"must be >= dt = {dt}, got {rec}"))
        elif rec is not None and not rec / dt <= _MAX_STEPS:
            out.append(("sim.record_every",
                        f"must be at most {_MAX_STEPS:.0e} steps of dt = {dt}, got {_brief(rec)}"))
    if len(out) > n0:
        return None
    return SimConfig(dt=dt, control_period=cp, duration=duration, seed=seed,
                     goal_tolerance=tol, record_every=rec)


def _parse_channel(raw: dict[str, Any], path: str, out: Problems) -> dict[str, Any] | None:
    """Validated [channel] values, only the keys given; None if any is wrong."""
    n0 = len(out)
    _check_keys(raw, _CHANNEL_SCHEMA, path, out)
    values: dict[str, Any] = {}
    for key in ("delay", "jitter", "loss", "range"):
        v = _number(raw, key, path, out, None)
        if v is not None:
            values[key] = v
    _at_least(values.get("delay"), 0.0, _join(path, "delay"), out)
    _at_least(values.get("jitter"), 0.0, _join(path, "jitter"), out)
    _probability(values.get("loss"), _join(path, "loss"), out)
    _at_least(values.get("range"), 0.0, _join(path, "range"), out, strict=True)
    if "burst" in raw:
        bpath = _join(path, "burst")
        burst = _table(raw, "burst", path, out)
        if burst is not None:
            _check_keys(burst, _BURST_SCHEMA, bpath, out)
            b: dict[str, float] = {}
            for key in _BURST_SCHEMA:
                required = key in ("p_good_bad", "p_bad_good")
                v = _number(burst, key, bpath, out, _MISSING if required else None)
                _probability(v, _join(bpath, key), out)
                if v is not None:
                    b[key] = v
            values["burst"] = b
    return None if len(out) > n0 else values


def _channel_config(values: dict[str, Any]) -> ChannelConfig:
    kwargs = dict(values)
    if "burst" in kwargs:
        kwargs["burst"] = BurstConfig(**kwargs["burst"])
    return ChannelConfig(**kwargs)


def _parse_net(raw: dict[str, Any], params: Params | None, out: Problems) -> NetConfig | None:
    n0 = len(out)
    _check_keys(raw, _SCHEMA["net"], "net", out)
    d = NetConfig()
    fleet = _string(raw, "fleet", "net", out, d.fleet)
    cell = _number(raw, "cell", "net", out, d.cell)
    if fleet is not None and not ID_PATTERN.fullmatch(fleet):
        out.append(("net.fleet", f"must match [a-z0-9_-]+ (it prefixes every key), got {fleet!r}"))
    _at_least(cell, 0.0, "net.cell", out)
    if cell is not None and cell > 0 and params is not None and cell < params.R_c:
        # A neighbour within R_c must lie in the 3×3 cells around an agent.
        out.append(("net.cell", f"must be 0 (= R_c) or >= R_c = {params.R_c}, got {cell}"))
    return None if len(out) > n0 else NetConfig(fleet=fleet, cell=cell)


def _parse_agent(raw: Any, i: int, params: Params | None, out: Problems) -> AgentSpec | None:
    path = f"agents[{i}]"
    if not isinstance(raw, dict):
        out.append((path, f"must be a table, got {_show(raw)}"))
        return None
    n0 = len(out)
    _check_keys(raw, _AGENT_SCHEMA, path, out)
    aid = _string(raw, "id", path, out)
    if aid is not None and not ID_PATTERN.fullmatch(aid):
        out.append((f"{path}.id", f"must match [a-z0-9_-]+, got {aid!r}"))
    cls = _string(raw, "class", path, out)
    if cls is not None and cls not in ("A", "B"):
        out.append((f"{path}.class", f"must be \"A\" or \"B\", got {cls!r}"))
        cls = None
    start = _vector(raw, "start", path, out, (3,), "[x, y, theta]")
    if "start" not in raw:
        out.append((f"{path}.start", "is required"))
    goal = _vector(raw, "goal", path, out, (2, 3), "[x, y] or [x, y, theta]")
    speed, turn_rate = _DEFAULT_SPEED, 0.0
    if cls == "A":
        if "goal" not in raw:
            out.append((f"{path}.goal", "is required for class-A agents"))
        for key in ("speed", "turn_rate"):
            if key in raw:
                out.append((f"{path}.{key}", "only class-B agents take a speed and turn_rate; "
                            "a class-A agent's motion comes from the protocol"))
    elif cls == "B":
        speed = _number(raw, "speed", path, out, _DEFAULT_SPEED)
        turn_rate = _number(raw, "turn_rate", path, out, 0.0)
        _at_least(speed, 0.0, f"{path}.speed", out)
        if turn_rate is not None and not -MAX_RATE <= turn_rate <= MAX_RATE:
            out.append((f"{path}.turn_rate",
                        f"must be within ±{MAX_RATE:g} rad/s, got {_brief(turn_rate)}"))
        if speed is not None and params is not None and speed > params.u_max:
            out.append((f"{path}.speed", f"must be <= u_max = {params.u_max}, got {speed}"))
    if len(out) > n0:
        return None
    if goal is not None and len(goal) == 2:
        # Default θ_g to the bearing from the start, so that the agent lies
        # behind the goal of the dipole field (8) instead of sweeping a loop.
        goal = (*goal, math.atan2(goal[1] - start[1], goal[0] - start[0]))
    return AgentSpec(id=aid, cls=cls, start=start, goal=goal, speed=speed, turn_rate=turn_rate)


def _parse_obstacle(raw: Any, i: int, out: Problems) -> Obstacle | None:
    path = f"obstacles[{i}]"
    if not isinstance(raw, dict):
        out.append((path, f"must be a table, got {_show(raw)}"))
        return None
    n0 = len(out)
    _check_keys(raw, _OBSTACLE_SCHEMA, path, out)
    center = _vector(raw, "center", path, out, (2,), "[x, y]")
    if "center" not in raw:
        out.append((f"{path}.center", "is required"))
    radius = _number(raw, "radius", path, out)
    blend = _number(raw, "blend", path, out, _DEFAULT_BLEND)
    _at_least(radius, 0.0, f"{path}.radius", out, strict=True)
    _at_least(blend, 0.0, f"{path}.blend", out, strict=True)
    for key, v in (("radius", radius), ("blend", blend)):
        if v is not None and v > _MAX_COORD:
            out.append((f"{path}.{key}", f"must be <= {_MAX_COORD:.0e} m, got {_brief(v)}"))
    if len(out) > n0:
        return None
    return Obstacle(center=center, radius=radius, blend=blend)


def _parse_fault(raw: Any, i: int, agents: dict[str, AgentSpec], agents_ok: bool,
                 out: Problems) -> Fault | None:
    path = f"faults[{i}]"
    if not isinstance(raw, dict):
        out.append((path, f"must be a table, got {_show(raw)}"))
        return None
    n0 = len(out)
    _check_keys(raw, _FAULT_SCHEMA, path, out)
    at = _number(raw, "at", path, out)
    _at_least(at, 0.0, f"{path}.at", out)
    kind = _string(raw, "kind", path, out)
    if kind is not None and kind not in FAULT_KINDS:
        close = difflib.get_close_matches(kind, FAULT_KINDS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        out.append((f"{path}.kind", f"unknown fault kind {kind!r}{hint}; "
                    f"known kinds: {', '.join(FAULT_KINDS)}"))
        kind = None

    targets: tuple[str, ...] = ()
    tpath = f"{path}.targets"
    raw_targets = raw.get("targets", _MISSING)
    if raw_targets is _MISSING:
        out.append((tpath, "is required"))
    elif not isinstance(raw_targets, list) or not all(isinstance(t, str) for t in raw_targets):
        out.append((tpath, f"must be an array of agent ids, got {_show(raw_targets)}"))
    elif not raw_targets:
        out.append((tpath, "must name at least one agent"))
    else:
        targets = tuple(raw_targets)
        seen: set[str] = set()
        for t in targets:
            if t in seen:
                out.append((tpath, f"names {t!r} twice"))
            seen.add(t)
            # An unknown id may only be a consequence of a broken agent entry,
            # already reported; do not pile a second message on it.
            if t not in agents and agents_ok:
                out.append((tpath, f"unknown agent {t!r}"))
            elif t in agents and agents[t].cls != "A":
                out.append((tpath, f"{t!r} is class-B; faults target class-A agents"))

    duration = _number(raw, "duration", path, out, None)
    if "duration" in raw:
        _at_least(duration, 0.0, f"{path}.duration", out, strict=True)
        if kind is not None and kind not in _KINDS_WITH_DURATION:
            out.append((f"{path}.duration", f"a {kind!r} fault takes no duration (only "
                        f"{', '.join(_KINDS_WITH_DURATION)} do)"))

    channel = None
    cpath = f"{path}.channel"
    if "channel" in raw:
        if kind is not None and kind != "degrade":
            out.append((cpath, f"a {kind!r} fault takes no channel (only 'degrade' does)"))
        ctable = _table(raw, "channel", path, out)
        if ctable is not None:
            if not ctable:
                out.append((cpath, "must set at least one of "
                            f"{', '.join(_CHANNEL_SCHEMA)}"))
            channel = _parse_channel(ctable, cpath, out)
    elif kind == "degrade":
        out.append((cpath, "is required for a 'degrade' fault"))

    if len(out) > n0:
        return None
    return Fault(at=at, kind=kind, targets=targets, duration=duration, channel=channel)


def _array(data: Mapping[str, Any], key: str, out: Problems) -> list[Any]:
    v = data.get(key, [])
    if not isinstance(v, list):
        out.append((key, f"must be an array of tables ([[{key}]]), got {_show(v)}"))
        return []
    return v


def _default_name(source: str) -> str:
    if source.startswith("bundled:"):
        return source.removeprefix("bundled:")
    if source.startswith("<"):
        return "unnamed"
    return Path(source).stem


# ----------------------------------------------------------------------------
# Geometry checks
# ----------------------------------------------------------------------------


def _check_geometry(agents: list[tuple[int, AgentSpec]], obstacles: list[tuple[int, Obstacle]],
                    params: Params, out: Problems) -> None:
    d_m = params.d_m
    for n, (i, a) in enumerate(agents):
        for j, b in agents[n + 1:]:
            d = math.dist(a.start[:2], b.start[:2])
            if d < d_m:
                out.append((f"agents[{i}].start",
                            f"starts of {a.id!r} and {b.id!r} (agents[{j}]) are {d:.3f} m "
                            f"apart, closer than d_m = {d_m}"))
    goals = [(i, a) for i, a in agents if a.cls == "A"]
    for n, (i, a) in enumerate(goals):
        for j, b in goals[n + 1:]:
            d = math.dist(a.goal[:2], b.goal[:2])
            if d < d_m:
                out.append((f"agents[{i}].goal",
                            f"goals of {a.id!r} and {b.id!r} (agents[{j}]) are {d:.3f} m "
                            f"apart, closer than d_m = {d_m}"))

    def zone(o: Obstacle) -> float:
        return o.radius + params.rho + params.rho_eps  # ϱ_Z

    for i, a in goals:
        for k, o in obstacles:
            for what, q in (("start", a.start), ("goal", a.goal)):
                d = math.dist(q[:2], o.center)
                if d < zone(o):
                    out.append((f"agents[{i}].{what}",
                                f"{what} of {a.id!r} lies inside the zone of obstacles[{k}] "
                                f"({d:.3f} m from its centre < radius + rho + rho_eps "
                                f"= {zone(o):.3f} m)"))
    for n, (i, o) in enumerate(obstacles):
        for j, p in obstacles[n + 1:]:
            d = math.dist(o.center, p.center)
            need = zone(o) + zone(p)
            if d < need:
                out.append((f"obstacles[{i}]",
                            f"zones of obstacles[{i}] and obstacles[{j}] overlap (16): centres "
                            f"{d:.3f} m apart, need >= {need:.3f} m"))


# ----------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------


def parse_scenario(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate raw scenario data (as read from TOML) into a `Scenario`.

    Every problem is collected before raising `ScenarioError`. Rules: unknown
    keys anywhere; wrong types (a boolean is not a number, ints stand for
    floats, `sim.seed` is an integer); NaN and infinities; `[params]` and
    `[robust]` by their own `problems()`; `[sim]` timing (dt > 0, control_period
    a whole number of steps and <= duration, duration, goal_tolerance > 0,
    record_every >= dt; at most 1e10 steps of dt in any of them);
    `[channel]` (delays >= 0, probabilities in [0, 1], range > 0); `[net]`;
    agents (at least one class-A, ids unique and well formed, starts pairwise
    >= d_m, class-A goals pairwise >= d_m, class-A starts and goals outside
    every obstacle zone ϱ_Z, x and y within ±1e5 m, theta ±1e5 rad, a class-B's
    turn_rate ±1e3 rad/s); obstacles (radius and blend > 0 and <= 1e5 m, centres
    within ±1e5 m, zones disjoint, (16)); faults (kind, class-A targets, duration and channel only
    where they apply).
    """
    out: Problems = []
    if not isinstance(data, Mapping):
        raise ScenarioError([(source, f"a scenario must be a table, got {_show(data)}")], source)
    _check_keys(data, _SCHEMA, "", out)

    name = _string(data, "name", "", out, _default_name(source))
    if name is not None and not name.strip():
        out.append(("name", "must not be empty"))

    raw = _table(data, "params", "", out)
    params = _from_dataclass(Params, raw, "params", out) if raw is not None else None
    raw = _table(data, "robust", "", out)
    robust = _from_dataclass(Robust, raw, "robust", out) if raw is not None else None
    raw = _table(data, "sim", "", out)
    sim = _parse_sim(raw, out) if raw is not None else None
    raw = _table(data, "channel", "", out)
    channel_values = _parse_channel(raw, "channel", out) if raw is not None else None
    raw = _table(data, "net", "", out)
    net = _parse_net(raw, params, out) if raw is not None else None

    n0 = len(out)
    raw_agents = _array(data, "agents", out)
    agents: list[tuple[int, AgentSpec]] = []
    first_index: dict[str, int] = {}
    for i, entry in enumerate(raw_agents):
        spec = _parse_agent(entry, i, params, out)
        if isinstance(entry, dict) and isinstance(entry.get("id"), str):
            aid = entry["id"]
            if aid in first_index:
                out.append((f"agents[{i}].id",
                            f"duplicate id {aid!r} (also agents[{first_index[aid]}])"))
                spec = None
            else:
                first_index[aid] = i
        if spec is not None:
            agents.append((i, spec))
    agents_ok = len(out) == n0
    if not raw_agents and isinstance(data.get("agents", []), list):
        out.append(("agents", "a scenario needs at least one agent ([[agents]])"))
    elif agents_ok and not any(a.cls == "A" for _, a in agents):
        out.append(("agents", "a scenario needs at least one class-A agent"))

    obstacles = [(i, o) for i, entry in enumerate(_array(data, "obstacles", out))
                 if (o := _parse_obstacle(entry, i, out)) is not None]
    if params is not None:
        _check_geometry(agents, obstacles, params, out)

    by_id = {a.id: a for _, a in agents}
    faults = [f for i, entry in enumerate(_array(data, "faults", out))
              if (f := _parse_fault(entry, i, by_id, agents_ok, out)) is not None]

    if out:
        raise ScenarioError(out, source)
    return Scenario(
        name=name, params=params, robust=robust, sim=sim,
        channel=_channel_config(channel_values), net=net,
        agents=tuple(a for _, a in agents), obstacles=tuple(o for _, o in obstacles),
        faults=tuple(faults), source=source,
    )


def _parse_value(text: str) -> Any:
    try:
        parsed = tomllib.loads("v = " + text)
    except ValueError:  # TOMLDecodeError, or an integer too long to convert
        return text
    # "1\nx = 2" parses to two keys; that is not one value, so keep it a string.
    return parsed["v"] if parsed.keys() == {"v"} else text


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of raw scenario data with `KEY=VALUE` overrides applied.

    KEY is a dotted path into the schema (`channel.loss`, `channel.burst.p_good_bad`);
    an entry of an array of tables is selected by index (`obstacles.0.radius`),
    and agents also by id (`agents.a03.goal`; an all-digit segment is always an
    index). VALUE is a TOML value, or the raw text when it does not parse as one.
    Missing tables are created; unknown keys and missing entries raise
    `ScenarioError` naming the KEY.
    """
    root = copy.deepcopy(dict(data))
    out: Problems = []
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        segs = key.split(".")
        if not sep or not all(segs):
            out.append((item, "expected KEY=VALUE with a dotted KEY, e.g. channel.loss=0.3"))
            continue
        problem = _set_path(root, segs, _parse_value(text))
        if problem:
            out.append((key, problem))
    if out:
        raise ScenarioError(out, "--set")
    return root


def _set_path(root: dict[str, Any], segs: list[str], value: Any) -> str | None:
    """Set root[segs] = value following the schema; a problem message or None."""
    node: Any = root
    schema: Any = _SCHEMA
    for n, seg in enumerate(segs):
        here = ".".join(segs[:n + 1])
        last = n == len(segs) - 1
        if isinstance(schema, list):
            array = segs[n - 1]
            if seg.isdigit():
                idx = int(seg)
                if idx >= len(node):
                    return f"no entry {array}[{idx}] (the scenario has {len(node)} {array})"
            elif array == "agents":
                ids = [e.get("id") if isinstance(e, dict) else None for e in node]
                if seg not in ids:
                    return f"no agent with id {seg!r}"
                idx = ids.index(seg)
            else:
                return f"entries of {array} are selected by index, got {seg!r}"
            if last:
                node[idx] = value
                return None
            node, schema = node[idx], schema[0]
            if not isinstance(node, dict):
                return f"{array}[{idx}] is not a table"
            continue
        if seg not in schema:
            return _unknown_key(seg, list(schema))
        if last:
            node[seg] = value
            return None
        sub = schema[seg]
        if sub is None:
            return f"{here} is a value, not a table"
        if isinstance(sub, list):
            if seg not in node:
                return f"the scenario has no {seg}"
            child = node[seg]
            if not isinstance(child, list):
                return f"{here} is not an array of tables"
        else:
            child = node.setdefault(seg, {})
            if not isinstance(child, dict):
                return f"{here} is not a table"
        node, schema = child, sub
    return None  # unreachable: the loop returns at the last segment


def _scenario_dir() -> Any:
    return resources.files(__package__ or "protocol").joinpath("scenarios")


def bundled_scenarios() -> list[str]:
    """Names of the scenarios shipped in protocol/scenarios/."""
    return sorted(p.name.removesuffix(".toml") for p in _scenario_dir().iterdir()
                  if p.name.endswith(".toml"))


def _decode(blob: bytes, label: str) -> dict[str, Any]:
    try:
        # "utf-8-sig": a byte-order mark (Windows editors write one) is not an error
        return tomllib.loads(blob.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise ScenarioError([(label, f"not UTF-8 text: {exc}")], label) from None
    except ValueError as exc:  # TOMLDecodeError, or an integer too long to convert
        raise ScenarioError([(label, f"TOML syntax error: {exc}")], label) from None


def _read(spec: str | Path | None) -> tuple[dict[str, Any], str]:
    if spec is None:
        spec = DEFAULT_SCENARIO
    path = Path(spec)
    text = str(spec)
    looks_like_path = (isinstance(spec, Path) or text.endswith(".toml") or "/" in text
                       or "\\" in text)
    if not path.is_file() and not looks_like_path:
        names = bundled_scenarios()
        if text not in names:
            raise ScenarioError([("scenario", f"{text!r} is neither a file nor a bundled "
                                  f"scenario (bundled: {', '.join(names)})")], text)
        source = f"bundled:{text}"
        return _decode(_scenario_dir().joinpath(f"{text}.toml").read_bytes(), source), source
    try:
        blob = path.read_bytes()
    except OSError as exc:
        msg = f"cannot read scenario file: {exc.strerror or exc}"
        if path.stem in bundled_scenarios():
            msg += f" (the bundled scenario is named {path.stem!r}, without a path)"
        raise ScenarioError([(text, msg)], text) from None
    return _decode(blob, text), text


def load_scenario(spec: str | Path | None = None, overrides: Sequence[str] = ()) -> Scenario:
    """Read, override and validate a scenario.

    `spec` is a TOML file path or a bundled scenario name (None: DEFAULT_SCENARIO);
    an existing file wins over a bundled name. `overrides` are `KEY=VALUE`
    strings applied before validation (see `apply_overrides`). Raises
    `ScenarioError` for every kind of bad input.
    """
    data, source = _read(spec)
    return parse_scenario(apply_overrides(data, overrides), source)


def check_scenario(spec: str | Path | None, overrides: Sequence[str] = ()) -> list[tuple[str, str]]:
    """Every problem of a scenario as (path, message); empty when it is valid."""
    try:
        load_scenario(spec, overrides)
    except ScenarioError as exc:
        return list(exc.problems)
    return []


# The turn rate the rules near class-B were validated at (Params' default). Perturbed
# paper-20-classB, 48 variants on the ideal channel, 2026-12-25: runs breaking d_m at
# omega_max = 10, 5, 3 and 2 rad/s: 0, 1, 4 and 8 (docs/reliability.md §4.5).
_TURN_VALIDATED = 10.0  # rad/s
_TURN_MEASURED = "10, 5, 3 and 2 rad/s: 0, 1, 4 and 8 of 48 perturbed paper-20-classB runs"


def advisories(sc: Scenario) -> list[tuple[str, str]]:
    """What a valid scenario asks of the protocol beyond what it was validated for, as
    (field path, message): nothing is wrong with the file, but the run may break d_m
    where the defaults do not. Printed as notes by `zfleet validate`, `sim` and `run`;
    the exit code is not changed."""
    out: list[tuple[str, str]] = []
    om = sc.params.omega_max
    if sc.class_b and om < _TURN_VALIDATED:
        out.append(("params.omega_max",
                    f"{om:.12g} rad/s with class-B agents: a robot that turns slower than "
                    f"{_TURN_VALIDATED:g} rad/s may not turn away from a class-B in the "
                    f"time between sensing it at R_c and its reaching d_m (runs breaking "
                    f"d_m at {_TURN_MEASURED}; README, known limits)"))
    return out

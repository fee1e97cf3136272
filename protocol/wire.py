"""The wire format and every Zenoh key expression zfleet uses.

This module is the single owner of what goes on the network: the message
types, their msgpack encoding, the validation of untrusted payloads, the
receiver-side filters (replay, incarnation, flood) and the key layout. It is
pure: no Zenoh import, no I/O, so the agent, the world and the tests share it.

Payloads
--------
A payload is one msgpack array ``[WIRE_VERSION, TAG, field, ...]`` (arrays, not
maps: the field names are this module, not the bytes). Tags: 1 State, 2 Control,
3 Odometry, 4 Sensed, 5 Clock, 6 Observation. ``decode`` treats every payload as hostile: it
checks the size before unpacking, unpacks with bounded lengths and no ext types,
bounds the nesting depth, then checks version, schema (exact types: a bool is
not an int, an int is accepted where a float is expected), finiteness, ids and
ranges, in that order, and raises ``WireError(reason, detail)`` with a reason
from a fixed set. No other exception escapes ``decode`` (fuzz-tested).
``encode`` runs the same checks, so a sender cannot publish what receivers
would reject. ``WireError`` subclasses ``ValueError``.

Size: ``MAX_PAYLOAD`` (4096 bytes) bounds every message an agent, or anyone on
the network, can publish. ``Observation`` and ``Sensed``, which only the world
sends to one agent, may carry up to ``MAX_BODIES`` bodies and are bounded by
``MAX_SENSED_PAYLOAD`` instead (256 bodies with 32-character ids do not fit in
4096 bytes).

Keys (``<fleet>/@v1/...``)
--------------------------
``@v1`` is a verbatim chunk: Zenoh matches it only literally, so ``<fleet>/**``
does NOT match these keys; filters and ACLs must say ``<fleet>/@v1/**``.

- ``<fleet>/@v1/cell/<cx>/<cy>/state/<id>``: "field mode" (no world process).
  The network is the channel: an agent publishes its State on the key of its
  cell and subscribes to the 3×3 cells around it (``state_sub_key`` ×
  ``cells_around``), re-subscribing when it changes cell, so its traffic grows
  with local density, not with fleet size. Cells are squares of side >= R_c.
- With a world process, the world plays the radio channel, so agents never hear
  each other directly: an agent publishes on
  ``<fleet>/@v1/tx/cell/<cx>/<cy>/state/<id>`` (the world subscribes
  ``<fleet>/@v1/tx/**``), the link model decides per receiver, and the world
  re-publishes the unchanged bytes on
  ``<fleet>/@v1/rx/<receiver>/cell/<cx>/<cy>/state/<sender>``, keyed by the
  sender's cell; each agent subscribes ``<fleet>/@v1/rx/<own id>/cell/<cx>/<cy>/state/*``
  for the 3×3 cells around its own, so region scoping holds here too.
- ``<fleet>/@v1/agent/<id>/control`` (agent → world), ``.../obs`` (world → that
  agent: its Observation each period; ``.../odom`` and ``.../sensed`` are the
  same content split, for tools), ``<fleet>/@v1/world/clock`` (world → all),
  ``<fleet>/@v1/world/summary`` (the final summary JSON bytes).
- Presence is Zenoh liveliness: ``<fleet>/@v1/alive/<id>`` per agent,
  ``<fleet>/@v1/world/alive`` for the world, ``<fleet>/@v1/launcher/alive`` for
  zfleet run's launcher.

Receivers compare the id in the key with the sender in the payload
(``id_mismatch``), then run ``SeqFilter`` (``replay``, ``old_incarnation``);
``RateLimiter`` yields ``flood``. ``Gate`` chains all of it in that order.
"""

from __future__ import annotations

import math
import operator
import re
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, NamedTuple

import msgpack

WIRE_VERSION = 1

MAX_PAYLOAD = 4096  # bytes, every message but Sensed
MAX_BODIES = 256  # bodies in one Sensed message
# 256 bodies × ≤ 72 bytes (32-char id) + header ≈ 18.5 kB; rounded up.
MAX_SENSED_PAYLOAD = 24576  # bytes
MAX_DEPTH = 3  # array nesting: message → bodies → body
MAX_ID_LEN = 32
MAX_FLEET_LEN = 64

# "Absurd value" bounds: generous enough for any real run, tight enough that
# downstream arithmetic (squares of distances, products of speeds) stays sane.
MAX_POS = 1e6  # m, |x|, |y|
MAX_RATE = 1e3  # m/s and rad/s, |u|, |omega|, |speed|
MAX_ANGLE = 1e6  # rad, |theta|, |phi| (headings need not be wrapped)
MAX_TIME = 1e12  # s, |t| (Unix-epoch seconds fit: field mode may use them)
MAX_CLOCK_SPEED = 1e6  # 1, the world's time factor
MAX_INT = 2**63 - 1  # seq, incarnation, step: fit an int64 everywhere

# Rejection reasons (the fixed vocabulary of WireError.reason and of counters).
UNDECODABLE = "undecodable"
TOO_LARGE = "too_large"
VERSION = "version"
SCHEMA = "schema"
NON_FINITE = "non_finite"
BAD_ID = "bad_id"
RANGE = "range"
ID_MISMATCH = "id_mismatch"
REPLAY = "replay"
OLD_INCARNATION = "old_incarnation"
FLOOD = "flood"
STALE = "stale"  # well-formed but about a moment already past (a resumed process's backlog)

DECODE_REASONS = (UNDECODABLE, TOO_LARGE, VERSION, SCHEMA, NON_FINITE, BAD_ID, RANGE)
REJECT_REASONS = (*DECODE_REASONS, ID_MISMATCH, REPLAY, OLD_INCARNATION, FLOOD, STALE)

_ID_RE = re.compile(rf"[a-z0-9_-]{{1,{MAX_ID_LEN}}}")
_FLEET_RE = re.compile(rf"[a-z0-9_-]{{1,{MAX_FLEET_LEN}}}")
# Canonical integers only ("-0", "+1", "007" are not cell indices): one key per cell.
_INT_RE = re.compile(r"-?(?:0|[1-9][0-9]{0,14})")


class WireError(ValueError):
    """A payload or key was rejected; ``reason`` is one of ``REJECT_REASONS``."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(reason, detail)  # args kept so the error pickles
        self.reason = reason
        self.detail = detail

    def __str__(self) -> str:
        return f"{self.reason}: {self.detail}" if self.detail else self.reason


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True, slots=True)
class State:
    """An agent's broadcast state (§5 of interfaces.md); agent → world / agents."""

    sender: str  # agent id
    incarnation: int  # >= 0, e.g. process start time in ns: a restart has a larger one
    seq: int  # >= 0, strictly increasing within one incarnation
    t: float  # s, sender's simulated time
    x: float  # m
    y: float  # m
    theta: float  # rad, heading
    u: float  # m/s, the linear speed it is applying
    phi: float  # rad, direction of its vector field
    b: bool  # has a class-B neighbour (Assumption 5)
    mu: bool  # µ: some class-A neighbour reported b
    nc: bool = False  # not cooperating with class-A neighbours this period (docs/protocol.md)
    jam: bool = False  # jammed: parked neighbours step aside for it (docs/protocol.md §8)
    # b is set by silent class-A bodies alone, no true class-B (docs/protocol.md §8)
    b_silent: bool = False


@dataclass(frozen=True, slots=True)
class Control:
    """The control an agent applies for one period; agent → world."""

    sender: str  # agent id
    incarnation: int  # >= 0
    seq: int  # >= 0
    t: float  # s, start time of the control period it applies to
    u: float  # m/s
    omega: float  # rad/s
    step: int = 0  # control-period index it answers (the world's Observation.step)
    rejected: int = 0  # messages this incarnation rejected so far (cumulative)
    misses: int = 0  # control deadlines this incarnation missed so far (cumulative)
    ages: tuple[float, ...] = ()  # s, age of each neighbour's information used this period
    # the commands for the periods after ``step``, flat (u₁ m/s, ω₁ rad/s, u₂, ω₂, ...):
    # what the world plays while this agent's next controls are late (protocol.contingency)
    plan: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class Odometry:
    """An agent's own true pose; world → that agent."""

    t: float  # s
    x: float  # m
    y: float  # m
    theta: float  # rad
    step: int  # control-period index


class Body(NamedTuple):
    """One sensed body (compares equal to the plain tuple of its fields)."""

    id: str
    x: float  # m
    y: float  # m
    theta: float  # rad
    speed: float  # m/s, measured
    is_b: bool  # class B (silent / uncooperative)


@dataclass(frozen=True, slots=True)
class Sensed:
    """Every body within R_c of one agent (class A and B); world → that agent."""

    t: float  # s
    bodies: tuple[Body, ...]  # at most MAX_BODIES


@dataclass(frozen=True, slots=True)
class Clock:
    """The world clock; world → all."""

    t: float  # s, simulated time
    step: int  # integration step index
    speed: float  # 1, simulated seconds per wall second
    running: bool


@dataclass(frozen=True, slots=True)
class Observation:
    """What one agent perceives at the start of a control period; world → that agent.

    Its own true pose (odometry) and every body within R_c (sensing), plus how
    many state messages the world has delivered to it so far, so that the agent
    can wait for those still in flight before deciding (briefly in real time, for
    all of them in lock-step).
    """

    t: float  # s, simulated time of the period's start
    step: int  # control-period index
    x: float  # m
    y: float  # m
    theta: float  # rad
    bodies: tuple[Body, ...]  # at most MAX_BODIES
    n_rx: int = 0  # state messages delivered to this agent at or before t


Message = State | Control | Odometry | Sensed | Clock | Observation

# Field kinds drive validation. Order of fields = order on the wire.
_ID, _UINT, _TIME, _POS, _ANGLE, _RATE, _BOOL, _FACTOR, _BODIES, _AGES, _PLAN = range(11)
MAX_AGES = 64  # ages carried in one Control
MAX_PLAN = 100  # periods of contingency plan in one Control (protocol.contingency.MAX_PLAN)
_FLOAT_KINDS = frozenset((_TIME, _POS, _ANGLE, _RATE, _FACTOR))
_BOUND = {_TIME: MAX_TIME, _POS: MAX_POS, _ANGLE: MAX_ANGLE, _RATE: MAX_RATE}

_SCHEMAS: dict[type, tuple[int, tuple[tuple[str, int], ...]]] = {
    State: (1, (("sender", _ID), ("incarnation", _UINT), ("seq", _UINT), ("t", _TIME),
                ("x", _POS), ("y", _POS), ("theta", _ANGLE), ("u", _RATE),
                ("phi", _ANGLE), ("b", _BOOL), ("mu", _BOOL), ("nc", _BOOL), ("jam", _BOOL),
                ("b_silent", _BOOL))),
    Control: (2, (("sender", _ID), ("incarnation", _UINT), ("seq", _UINT), ("t", _TIME),
                  ("u", _RATE), ("omega", _RATE), ("step", _UINT), ("rejected", _UINT),
                  ("misses", _UINT), ("ages", _AGES), ("plan", _PLAN))),
    Odometry: (3, (("t", _TIME), ("x", _POS), ("y", _POS), ("theta", _ANGLE),
                   ("step", _UINT))),
    Sensed: (4, (("t", _TIME), ("bodies", _BODIES))),
    Clock: (5, (("t", _TIME), ("step", _UINT), ("speed", _FACTOR), ("running", _BOOL))),
    Observation: (6, (("t", _TIME), ("step", _UINT), ("x", _POS), ("y", _POS),
                      ("theta", _ANGLE), ("bodies", _BODIES), ("n_rx", _UINT))),
}
_BY_TAG = {tag: (cls, fields) for cls, (tag, fields) in _SCHEMAS.items()}
_BODY_KINDS = (_ID, _POS, _POS, _ANGLE, _RATE, _BOOL)
_BODY_FIELDS = tuple((f"body.{n}", k) for n, k in zip(Body._fields, _BODY_KINDS, strict=True))


# --------------------------------------------------------------------------- validation


def _coerce(kind: int, v: Any, where: str) -> Any:
    """Exact-type check of one scalar; returns the canonical Python value."""
    if kind == _ID:
        if type(v) is not str:
            raise WireError(SCHEMA, f"{where}: expected str, got {type(v).__name__}")
        return v
    if kind == _BOOL:
        if type(v) is not bool:
            raise WireError(SCHEMA, f"{where}: expected bool, got {type(v).__name__}")
        return v
    if kind == _UINT:
        if type(v) is not int:
            raise WireError(SCHEMA, f"{where}: expected int, got {type(v).__name__}")
        return v
    # float kinds: an int is a float that msgpack packed compactly; a bool is not.
    t = type(v)
    if t is float:
        return v
    if t is int:
        try:
            return float(v)
        except OverflowError:  # cannot happen for msgpack ints; kept for encode()
            raise WireError(RANGE, f"{where}: {v} out of float range") from None
    raise WireError(SCHEMA, f"{where}: expected float, got {t.__name__}")


def _check_fields(fields: tuple[tuple[str, int], ...], values: tuple) -> list[Any]:
    """Schema, then finiteness, then ids, then ranges; returns the coerced values.

    Staged so that a payload with one fault gets that fault's reason whatever
    the field order, and a schema fault is reported before a value fault
    (each Sensed body is checked as a unit, within the schema stage).
    """
    out: list[Any] = []
    for (name, kind), v in zip(fields, values, strict=True):
        if kind == _BODIES:
            out.append(_check_bodies(v))
        elif kind == _AGES:
            out.append(_check_ages(v))
        elif kind == _PLAN:
            out.append(_check_plan(v))
        else:
            out.append(_coerce(kind, v, name))
    for (name, kind), v in zip(fields, out, strict=True):
        if kind in _FLOAT_KINDS and not math.isfinite(v):
            raise WireError(NON_FINITE, f"{name}={v}")
        if kind in (_AGES, _PLAN) and not all(math.isfinite(a) for a in v):
            raise WireError(NON_FINITE, f"{name}")
    for (name, kind), v in zip(fields, out, strict=True):
        if kind == _ID and not _ID_RE.fullmatch(v):
            raise WireError(BAD_ID, f"{name}={v[:40]!r}")
    for (name, kind), v in zip(fields, out, strict=True):
        if kind == _UINT:
            if not 0 <= v <= MAX_INT:
                raise WireError(RANGE, f"{name}={v}")
        elif kind == _FACTOR:
            if not 0.0 <= v <= MAX_CLOCK_SPEED:
                raise WireError(RANGE, f"{name}={v}")
        elif kind in _BOUND and abs(v) > _BOUND[kind]:
            raise WireError(RANGE, f"{name}={v}")
        elif ((kind == _AGES and not all(0.0 <= a <= MAX_TIME for a in v))
              or (kind == _PLAN and not all(abs(a) <= MAX_RATE for a in v))):
            raise WireError(RANGE, f"{name}")
    return out


def _check_bodies(v: Any) -> tuple[Body, ...]:
    if type(v) is not tuple and type(v) is not list:
        raise WireError(SCHEMA, f"bodies: expected array, got {type(v).__name__}")
    if len(v) > MAX_BODIES:
        raise WireError(SCHEMA, f"bodies: {len(v)} > {MAX_BODIES}")
    out = []
    for i, body in enumerate(v):
        if type(body) is not tuple and type(body) is not list and type(body) is not Body:
            raise WireError(SCHEMA, f"bodies[{i}]: expected array")
        if len(body) != len(_BODY_KINDS):
            raise WireError(SCHEMA, f"bodies[{i}]: {len(body)} fields, expected 6")
        out.append(Body(*_check_fields(_BODY_FIELDS, tuple(body))))
    return tuple(out)


def _check_ages(v: Any) -> tuple[float, ...]:
    if type(v) is not tuple and type(v) is not list:
        raise WireError(SCHEMA, f"ages: expected array, got {type(v).__name__}")
    if len(v) > MAX_AGES:
        raise WireError(SCHEMA, f"ages: {len(v)} > {MAX_AGES}")
    # Types only here: finiteness and range are checked with the other fields,
    # so one payload's reason does not depend on the order of its fields.
    return tuple(_coerce(_TIME, a, f"ages[{i}]") for i, a in enumerate(v))


def _check_plan(v: Any) -> tuple[float, ...]:
    if type(v) is not tuple and type(v) is not list:
        raise WireError(SCHEMA, f"plan: expected array, got {type(v).__name__}")
    if len(v) > 2 * MAX_PLAN:
        raise WireError(SCHEMA, f"plan: {len(v)} values > {2 * MAX_PLAN}")
    if len(v) % 2:
        raise WireError(SCHEMA, f"plan: {len(v)} values, not (u, omega) pairs")
    return tuple(_coerce(_RATE, a, f"plan[{i}]") for i, a in enumerate(v))


def _depth_ok(obj: tuple, limit: int) -> bool:
    """True when no array is nested deeper than ``limit`` (iterative: no recursion)."""
    stack = [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        for item in node:
            if type(item) is tuple:
                if depth + 1 > limit:
                    return False
                stack.append((item, depth + 1))
    return True


def _ext_hook(code: int, data: bytes) -> Any:
    raise ValueError(f"ext type {code} not allowed")


def _max_payload(cls: type) -> int:
    return MAX_SENSED_PAYLOAD if cls is Sensed or cls is Observation else MAX_PAYLOAD


def encode(msg: Message) -> bytes:
    """Serialise a message; raises ``WireError`` if a receiver would reject it.

    Numpy scalars are accepted (converted to Python int/float/bool first).
    """
    spec = _SCHEMAS.get(type(msg))
    if spec is None:
        raise TypeError(f"not a wire message: {type(msg).__name__}")
    tag, fields = spec
    raw = []
    for name, kind in fields:
        v = getattr(msg, name)
        try:
            if kind == _BODIES:
                raw.append(tuple(_normalise_body(b) for b in v))
            elif kind == _AGES:
                raw.append(tuple(_tx_scalar(_TIME, a) for a in v))
            elif kind == _PLAN:
                raw.append(tuple(_tx_scalar(_RATE, a) for a in v))
            else:
                raw.append(_tx_scalar(kind, v))
        except (TypeError, ValueError) as e:
            raise WireError(SCHEMA, f"{name}: {e}") from None
    _check_fields(fields, tuple(raw))
    # Pack the uncoerced values: an integral float given as an int stays a 1-byte int.
    payload = msgpack.packb([WIRE_VERSION, tag, *raw], use_bin_type=True)
    if len(payload) > _max_payload(type(msg)):
        raise WireError(TOO_LARGE, f"{len(payload)} bytes")
    return payload


def _tx_scalar(kind: int, v: Any) -> Any:
    """Sender-side leniency: numpy scalars become Python ones; bools stay bools
    (and so still fail a numeric field, as they would on the receiver)."""
    if type(v) is bool or type(v) is str:
        return v  # and so still fails a numeric field, as it would on the receiver
    if kind in _FLOAT_KINDS:
        if hasattr(v, "dtype") and v.dtype.kind == "b":
            return bool(v)  # numpy.bool_: not a number either
        return v if type(v) is int else float(v)  # ints stay compact on the wire
    if kind == _UINT:
        return operator.index(v)
    if kind == _BOOL:
        return bool(v) if hasattr(v, "dtype") else v  # numpy.bool_
    if kind == _ID:
        return str(v) if isinstance(v, str) else v  # numpy.str_
    return v


def _normalise_body(b: Any) -> tuple:
    return tuple(_tx_scalar(k, v) for k, v in zip(_BODY_KINDS, b, strict=True))


def decode(payload: bytes, expected: type | None = None) -> Message:
    """Parse an untrusted payload into a message, or raise ``WireError``.

    ``expected``: the message class the key promises; anything else is a
    ``schema`` error. Only ``WireError`` ever escapes.
    """
    try:
        return _decode(payload, expected)
    except WireError:
        raise
    except Exception as e:  # belt and braces: the fuzz test holds us to this
        raise WireError(UNDECODABLE, f"{type(e).__name__}") from None


def _decode(payload: bytes, expected: type | None) -> Message:
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise WireError(UNDECODABLE, f"payload is {type(payload).__name__}")
    n = len(payload)
    # Size first, before msgpack allocates anything.
    big = expected is None or expected is Sensed or expected is Observation
    limit = MAX_SENSED_PAYLOAD if big else MAX_PAYLOAD
    if n > limit:
        raise WireError(TOO_LARGE, f"{n} bytes > {limit}")
    try:
        obj = msgpack.unpackb(
            payload, raw=False, strict_map_key=True, use_list=False,
            max_str_len=4 * MAX_ID_LEN, max_bin_len=0, max_array_len=MAX_BODIES,
            max_map_len=0, max_ext_len=0, ext_hook=_ext_hook,
        )
    except Exception as e:
        raise WireError(UNDECODABLE, f"{type(e).__name__}: {str(e)[:80]}") from None
    if type(obj) is tuple and not _depth_ok(obj, MAX_DEPTH):
        raise WireError(UNDECODABLE, f"nesting deeper than {MAX_DEPTH}")
    if type(obj) is not tuple or len(obj) < 2:
        raise WireError(SCHEMA, "not an array [version, tag, ...]")
    version, tag = obj[0], obj[1]
    if type(version) is not int:
        raise WireError(SCHEMA, "version is not an int")
    if version != WIRE_VERSION:
        raise WireError(VERSION, f"version {version}, expected {WIRE_VERSION}")
    if type(tag) is not int or tag not in _BY_TAG:
        raise WireError(SCHEMA, f"unknown tag {tag!r}")
    cls, fields = _BY_TAG[tag]
    if expected is not None and cls is not expected:
        raise WireError(SCHEMA, f"got {cls.__name__}, expected {expected.__name__}")
    if n > _max_payload(cls):
        raise WireError(TOO_LARGE, f"{n} bytes > {_max_payload(cls)} for {cls.__name__}")
    if len(obj) != 2 + len(fields):
        raise WireError(SCHEMA, f"{cls.__name__}: {len(obj) - 2} fields, expected {len(fields)}")
    return cls(*_check_fields(fields, obj[2:]))


# --------------------------------------------------------------------------- receiver side


class SeqFilter:
    """Per-sender replay / reordering / incarnation filter.

    A sender's first message is accepted. A larger incarnation (a restarted
    process) resets its sequence; a smaller one is ``old_incarnation``; within
    an incarnation, ``seq <= last accepted`` is ``replay`` (this also drops
    messages that jitter reordered: a newer state already superseded them).
    Memory is bounded: past ``max_senders`` the least recently accepted sender
    is forgotten (its next message is then accepted as a first one), so keep
    ``max_senders`` well above the fleet size.
    """

    def __init__(self, max_senders: int = 4096) -> None:
        if max_senders < 1:
            raise ValueError("max_senders must be >= 1")
        self.max_senders = max_senders
        self._last: OrderedDict[str, tuple[int, int]] = OrderedDict()

    def accept(self, sender: str, incarnation: int, seq: int) -> str | None:
        """None if accepted (and recorded), else the reject reason."""
        last = self._last.get(sender)
        if last is not None:
            inc, s = last
            if incarnation < inc:
                return OLD_INCARNATION
            if incarnation == inc and seq <= s:
                return REPLAY
            self._last.move_to_end(sender)
        self._last[sender] = (incarnation, seq)
        if len(self._last) > self.max_senders:
            self._last.popitem(last=False)
        return None

    def last(self, sender: str) -> tuple[int, int] | None:
        """(incarnation, seq) last accepted from ``sender``, if remembered."""
        return self._last.get(sender)

    def forget(self, sender: str) -> None:
        self._last.pop(sender, None)

    def __len__(self) -> int:
        return len(self._last)


class RateLimiter:
    """Per-key token bucket: ``rate`` tokens per second, at most ``burst`` stored.

    ``now`` is whatever clock the rate is defined in (use simulated time when
    the world runs faster than the wall clock). A clock that goes backwards
    refills nothing. Memory is bounded by ``max_keys`` (least recently used
    keys are forgotten, i.e. start again with a full bucket).
    """

    def __init__(self, rate: float = 100.0, burst: float = 100.0, max_keys: int = 4096) -> None:
        if not (rate > 0 and burst >= 1 and max_keys >= 1):
            raise ValueError("need rate > 0, burst >= 1, max_keys >= 1")
        self.rate = float(rate)
        self.burst = float(burst)
        self.max_keys = max_keys
        self._buckets: OrderedDict[Any, tuple[float, float]] = OrderedDict()

    def allow(self, key: Any, now: float) -> bool:
        """Take one token for ``key`` at time ``now`` (s); False = over the rate."""
        if now != now:  # NaN: refuse rather than poison the bucket's clock
            return False
        b = self._buckets.get(key)
        if b is None:
            tokens = self.burst
        else:
            tokens, then = b
            if now > then:
                tokens = min(self.burst, tokens + (now - then) * self.rate)
            else:
                now = then
            self._buckets.move_to_end(key)
        ok = tokens >= 1.0
        self._buckets[key] = (tokens - 1.0 if ok else tokens, now)
        if len(self._buckets) > self.max_keys:
            self._buckets.popitem(last=False)
        return ok


class RejectCounter:
    """Counts rejections by reason (the ``messages.rejected`` figure)."""

    def __init__(self) -> None:
        self._n = dict.fromkeys(REJECT_REASONS, 0)

    def count(self, reason: str, n: int = 1) -> None:
        """Record ``n`` rejections for ``reason`` (must be in REJECT_REASONS)."""
        if reason not in self._n:
            raise ValueError(f"unknown reject reason {reason!r}")
        self._n[reason] += n

    def get(self, reason: str) -> int:
        return self._n[reason]

    __getitem__ = get

    @property
    def total(self) -> int:
        return sum(self._n.values())

    def as_dict(self) -> dict[str, int]:
        """Every reason (zeros included, for a stable schema) → count."""
        return dict(self._n)

    def merge(self, other: RejectCounter) -> None:
        for r, n in other._n.items():
            self._n[r] += n


class Gate:
    """The receiver-side pipeline for messages that carry a sender and seq.

    Order: size / rate limit per key id (before decoding, so a flood is cheap),
    decode, key id == payload sender, then ``SeqFilter``. ``admit`` returns the
    message or None and counts the reason in ``rejects``.
    """

    def __init__(self, expected: type = State, *, rate: float = 100.0, burst: float = 100.0,
                 max_senders: int = 4096) -> None:
        if expected not in (State, Control):
            raise ValueError("Gate is for State or Control")
        self.expected = expected
        self.rejects = RejectCounter()
        self.seq = SeqFilter(max_senders)
        self.limiter = RateLimiter(rate, burst, max_senders)
        self.last_reason: str | None = None

    def admit(self, key: str, payload: bytes, now: float) -> State | Control | None:
        reason: str | None
        msg = None
        try:
            key_id = sender_of(key)
            if not self.limiter.allow(key_id, now):
                reason = FLOOD
            else:
                msg = decode(payload, self.expected)
                if msg.sender != key_id:
                    reason = ID_MISMATCH
                else:
                    reason = self.seq.accept(msg.sender, msg.incarnation, msg.seq)
        except WireError as e:
            reason = e.reason
        self.last_reason = reason
        if reason is not None:
            self.rejects.count(reason)
            return None
        return msg


# --------------------------------------------------------------------------- keys


def _id(agent_id: str) -> str:
    if type(agent_id) is not str or not _ID_RE.fullmatch(agent_id):
        raise ValueError(f"bad agent id {agent_id!r}: need [a-z0-9_-]{{1,{MAX_ID_LEN}}}")
    return agent_id


def _fleet(fleet: str) -> str:
    if type(fleet) is not str or not _FLEET_RE.fullmatch(fleet):
        raise ValueError(f"bad fleet name {fleet!r}: need [a-z0-9_-]{{1,{MAX_FLEET_LEN}}}")
    return fleet


def _cell(c: int) -> int:
    if type(c) is bool:
        raise ValueError("cell index must be an int, not bool")
    return operator.index(c)


def valid_id(agent_id: str) -> bool:
    """True for ids matching ``[a-z0-9_-]{1,32}``."""
    return type(agent_id) is str and _ID_RE.fullmatch(agent_id) is not None


def cell_of(x: float, y: float, cell: float) -> tuple[int, int]:
    """The cell (floor(x/cell), floor(y/cell)) containing a point."""
    if not (cell > 0 and math.isfinite(cell) and math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"need finite x, y and cell > 0, got {x}, {y}, {cell}")
    return math.floor(x / cell), math.floor(y / cell)


def cells_around(cx: int, cy: int) -> list[tuple[int, int]]:
    """The 3×3 block of cells centred on (cx, cy), row by row, centre included."""
    cx, cy = _cell(cx), _cell(cy)
    return [(cx + dx, cy + dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]


def state_key(fleet: str, cx: int, cy: int, agent_id: str) -> str:
    """Field mode: ``<fleet>/@v1/cell/<cx>/<cy>/state/<id>``."""
    return f"{_fleet(fleet)}/@v1/cell/{_cell(cx)}/{_cell(cy)}/state/{_id(agent_id)}"


def state_sub_key(fleet: str, cx: int, cy: int) -> str:
    """Field mode: every agent's state in one cell."""
    return f"{_fleet(fleet)}/@v1/cell/{_cell(cx)}/{_cell(cy)}/state/*"


def tx_key(fleet: str, cx: int, cy: int, agent_id: str) -> str:
    """Agent → world: ``<fleet>/@v1/tx/cell/<cx>/<cy>/state/<id>``."""
    return f"{_fleet(fleet)}/@v1/tx/cell/{_cell(cx)}/{_cell(cy)}/state/{_id(agent_id)}"


def tx_sub_key(fleet: str) -> str:
    """What the world subscribes to: every agent's transmissions."""
    return f"{_fleet(fleet)}/@v1/tx/**"


def rx_key(fleet: str, receiver_id: str, cx: int, cy: int, sender_id: str) -> str:
    """World → one receiver, a copy delivered by the link model, keyed by the
    sender's cell: ``<fleet>/@v1/rx/<receiver>/cell/<cx>/<cy>/state/<sender>``."""
    return (f"{_fleet(fleet)}/@v1/rx/{_id(receiver_id)}/cell/{_cell(cx)}/{_cell(cy)}"
            f"/state/{_id(sender_id)}")


def rx_sub_key(fleet: str, receiver_id: str, cx: int, cy: int) -> str:
    """What an agent subscribes to (with a world), one per cell of its 3×3 block."""
    return f"{_fleet(fleet)}/@v1/rx/{_id(receiver_id)}/cell/{_cell(cx)}/{_cell(cy)}/state/*"


def obs_key(fleet: str, agent_id: str) -> str:
    """World → one agent: its ``Observation`` for each control period."""
    return f"{_fleet(fleet)}/@v1/agent/{_id(agent_id)}/obs"


def control_key(fleet: str, agent_id: str) -> str:
    return f"{_fleet(fleet)}/@v1/agent/{_id(agent_id)}/control"


def odom_key(fleet: str, agent_id: str) -> str:
    return f"{_fleet(fleet)}/@v1/agent/{_id(agent_id)}/odom"


def sensed_key(fleet: str, agent_id: str) -> str:
    return f"{_fleet(fleet)}/@v1/agent/{_id(agent_id)}/sensed"


def control_sub_key(fleet: str) -> str:
    """What the world subscribes to: every agent's control."""
    return f"{_fleet(fleet)}/@v1/agent/*/control"


def clock_key(fleet: str) -> str:
    return f"{_fleet(fleet)}/@v1/world/clock"


def summary_key(fleet: str) -> str:
    """The world publishes the final summary.json bytes here."""
    return f"{_fleet(fleet)}/@v1/world/summary"


def alive_key(fleet: str, agent_id: str) -> str:
    """Liveliness token of one agent."""
    return f"{_fleet(fleet)}/@v1/alive/{_id(agent_id)}"


def alive_sub_key(fleet: str) -> str:
    """Liveliness subscription / get for every agent's token."""
    return f"{_fleet(fleet)}/@v1/alive/*"


def world_alive_key(fleet: str) -> str:
    """Liveliness token of the world process."""
    return f"{_fleet(fleet)}/@v1/world/alive"


def launcher_alive_key(fleet: str) -> str:
    """Liveliness token of zfleet run's launcher, once it watches the world's clock (a
    world started with --signalled waits for it: the launcher applies the process
    faults at the clock's times)."""
    return f"{_fleet(fleet)}/@v1/launcher/alive"


def _split(key: str, n: int) -> list[str]:
    if type(key) is not str:
        raise WireError(BAD_ID, "key is not a str")
    parts = key.split("/")
    if len(parts) != n or not _FLEET_RE.fullmatch(parts[0]) or parts[1] != "@v1":
        raise WireError(BAD_ID, f"malformed key {key[:120]!r}")
    return parts


def _int_chunk(s: str, key: str) -> int:
    if not _INT_RE.fullmatch(s) or s == "-0":
        raise WireError(BAD_ID, f"bad cell index in {key[:120]!r}")
    return int(s)


def _id_chunk(s: str, key: str) -> str:
    if not _ID_RE.fullmatch(s):
        raise WireError(BAD_ID, f"bad id in {key[:120]!r}")
    return s


def parse_state_key(key: str) -> tuple[str, int, int, str]:
    """``<fleet>/@v1/cell/<cx>/<cy>/state/<id>`` → (fleet, cx, cy, id)."""
    p = _split(key, 7)
    if p[2] != "cell" or p[5] != "state":
        raise WireError(BAD_ID, f"not a state key {key[:120]!r}")
    return p[0], _int_chunk(p[3], key), _int_chunk(p[4], key), _id_chunk(p[6], key)


def parse_tx_key(key: str) -> tuple[str, int, int, str]:
    """``<fleet>/@v1/tx/cell/<cx>/<cy>/state/<id>`` → (fleet, cx, cy, id)."""
    p = _split(key, 8)
    if p[2] != "tx" or p[3] != "cell" or p[6] != "state":
        raise WireError(BAD_ID, f"not a tx key {key[:120]!r}")
    return p[0], _int_chunk(p[4], key), _int_chunk(p[5], key), _id_chunk(p[7], key)


def parse_rx_key(key: str) -> tuple[str, str, int, int, str]:
    """``<fleet>/@v1/rx/<receiver>/cell/<cx>/<cy>/state/<sender>`` →
    (fleet, receiver, cx, cy, sender)."""
    p = _split(key, 9)
    if p[2] != "rx" or p[4] != "cell" or p[7] != "state":
        raise WireError(BAD_ID, f"not an rx key {key[:120]!r}")
    return (p[0], _id_chunk(p[3], key), _int_chunk(p[5], key), _int_chunk(p[6], key),
            _id_chunk(p[8], key))


def parse_agent_key(key: str) -> tuple[str, str, str]:
    """``<fleet>/@v1/agent/<id>/<topic>`` → (fleet, id, topic), topic control|odom|sensed|obs."""
    p = _split(key, 5)
    if p[2] != "agent" or p[4] not in ("control", "odom", "sensed", "obs"):
        raise WireError(BAD_ID, f"not an agent key {key[:120]!r}")
    return p[0], _id_chunk(p[3], key), p[4]


def parse_alive_key(key: str) -> tuple[str, str]:
    """``<fleet>/@v1/alive/<id>`` → (fleet, id)."""
    p = _split(key, 4)
    if p[2] != "alive":
        raise WireError(BAD_ID, f"not an alive key {key[:120]!r}")
    return p[0], _id_chunk(p[3], key)


def sender_of(key: str) -> str:
    """The publishing agent's id named by a state, tx, rx or control key."""
    n = key.count("/") + 1 if type(key) is str else 0
    if n == 7:
        return parse_state_key(key)[3]
    if n == 8:
        return parse_tx_key(key)[3]
    if n == 9:
        return parse_rx_key(key)[4]
    if n == 5:
        _, agent_id, topic = parse_agent_key(key)
        if topic == "control":
            return agent_id
    raise WireError(BAD_ID, f"key names no sender: {str(key)[:120]!r}")

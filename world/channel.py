"""The radio link model: which agent-to-agent messages arrive, and when.

Pure and seeded (numpy), shared by the in-process simulator and the world
process, so both make the same decisions for the same seed. The world's Zenoh
relay only applies them; nothing here does I/O.

Per directed link (sender → receiver), in this order:

1. partition: a link to or from an isolated agent drops everything;
2. range: ``distance > range`` (or a non-finite distance) drops;
3. loss: independent Bernoulli loss ``loss``, and optionally a Gilbert–Elliott
   two-state chain ``burst = (p_good_bad, p_bad_good, loss_bad, loss_good)``.
   The chain steps once per message on that link (as in netem's ``gemodel``),
   starting in the good state, so bursts are measured in messages. The two
   compose: a message survives only if it survives both;
4. delivery at ``t_send + delay + U(0, jitter)``.

Jitter may reorder messages on a link. That is realistic and deliberate: the
receiver's ``SeqFilter`` rejects the older ones as replays.

Randomness: each link owns a generator seeded from
``SeedSequence([seed, domain tag, crc32(sender), crc32(receiver)])``, so its
draws do not depend on the order links are first used, nor on other links'
traffic. Every message on a stochastic link consumes exactly four uniforms
(loss, transition, burst loss, jitter), drawn in blocks of 256 messages, so for
one seed the n-th message of a link always sees the same numbers: raising
``loss`` only adds drops, and jitter values do not move when loss changes.
A link with no loss, no burst and no jitter never touches a generator.

``set_override`` applies a degraded configuration to every link touching the
given agents (both ends overridden: the worse of each field).
"""

from __future__ import annotations

import heapq
import math
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

_DOMAIN = zlib.crc32(b"zfleet.world.channel")  # keeps these streams apart from other seeded users
_STRIDE = 4  # uniforms per message: loss, GE transition, GE loss, jitter
_BLOCK = 256 * _STRIDE  # uniforms drawn per refill


def stable_hash(s: str) -> int:
    """A process-independent 32-bit hash (Python's hash() is salted per run)."""
    return zlib.crc32(s.encode("utf-8"))


def _field(obj: Any, name: str, default: Any) -> Any:
    if isinstance(obj, Mapping):
        return obj.get(name, default)
    return getattr(obj, name, default)


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """Impairments of one directed link."""

    delay: float = 0.0  # s, fixed latency
    jitter: float = 0.0  # s, extra latency uniform in [0, jitter)
    loss: float = 0.0  # 1, Bernoulli loss probability per message
    # Gilbert–Elliott (p_good_bad, p_bad_good, loss_bad, loss_good), or None
    burst: tuple[float, float, float, float] | None = None
    range: float = math.inf  # m, links longer than this drop

    def __post_init__(self) -> None:
        for name in ("delay", "jitter", "loss", "range"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                raise ValueError(f"channel.{name} must be a number, got {v!r}")
        if not (math.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"channel.delay must be finite and >= 0, got {self.delay}")
        if not (math.isfinite(self.jitter) and self.jitter >= 0):
            raise ValueError(f"channel.jitter must be finite and >= 0, got {self.jitter}")
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"channel.loss must be in [0, 1], got {self.loss}")
        if not self.range > 0:
            raise ValueError(f"channel.range must be > 0, got {self.range}")
        if self.burst is not None:
            if len(self.burst) != 4:
                raise ValueError(
                    "channel.burst must be (p_good_bad, p_bad_good, loss_bad, loss_good)")
            for name, v in zip(("p_good_bad", "p_bad_good", "loss_bad", "loss_good"),
                               self.burst, strict=True):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                    raise ValueError(f"channel.burst.{name} must be in [0, 1], got {v!r}")

    @classmethod
    def from_channel(cls, channel: Any, default_range: float) -> LinkConfig:
        """Build from a scenario's ``[channel]`` (attributes or a mapping).

        ``range`` missing or None → ``default_range`` (R_c). In ``burst``,
        ``loss_bad`` defaults to 1 and ``loss_good`` to 0 (simple Gilbert).
        """
        rng = _field(channel, "range", None)
        b = _field(channel, "burst", None)
        burst = None
        if b is not None:
            if isinstance(b, (tuple, list)):
                burst = tuple(float(v) for v in b)
            else:
                burst = (float(_field(b, "p_good_bad", 0.0)), float(_field(b, "p_bad_good", 1.0)),
                         float(_field(b, "loss_bad", 1.0)), float(_field(b, "loss_good", 0.0)))
        return cls(delay=float(_field(channel, "delay", 0.0)),
                   jitter=float(_field(channel, "jitter", 0.0)),
                   loss=float(_field(channel, "loss", 0.0)),
                   burst=burst,  # type: ignore[arg-type]
                   range=float(default_range if rng is None else rng))

    @property
    def stochastic(self) -> bool:
        """True when decisions need random numbers."""
        return self.loss > 0 or self.jitter > 0 or self.burst is not None

    def worse(self, other: LinkConfig) -> LinkConfig:
        """Field-wise worst of two configurations (a link both of whose ends are degraded)."""
        if self.burst is None or other.burst is None:
            burst = self.burst if other.burst is None else other.burst
        else:
            a, b = self.burst, other.burst
            burst = (max(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
        return LinkConfig(delay=max(self.delay, other.delay), jitter=max(self.jitter, other.jitter),
                          loss=max(self.loss, other.loss), burst=burst,
                          range=min(self.range, other.range))


class _Compiled:
    """A LinkConfig flattened for the hot path (plain attribute reads)."""

    __slots__ = ("bad_loss", "burst", "delay", "good_loss", "jitter", "loss", "p_bg", "p_gb",
                 "range", "stochastic")

    def __init__(self, c: LinkConfig) -> None:
        self.delay = float(c.delay)
        self.jitter = float(c.jitter)
        self.loss = float(c.loss)
        self.range = float(c.range)
        self.burst = c.burst is not None
        self.p_gb, self.p_bg, self.bad_loss, self.good_loss = c.burst or (0.0, 1.0, 0.0, 0.0)
        self.stochastic = c.stochastic


class _Link:
    __slots__ = ("bad", "buf", "i", "rng")

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.buf: list[float] = []
        self.i = 0
        self.bad = False  # Gilbert–Elliott state; links start good


def _as_ids(agent_ids: Iterable[str] | str) -> tuple[str, ...]:
    # A bare string is one id, not an iterable of one-letter ids.
    return (agent_ids,) if isinstance(agent_ids, str) else tuple(agent_ids)


class LinkModel:
    """Per-link delivery decisions. Counters count (message, receiver) decisions."""

    def __init__(self, config: LinkConfig, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed must be an int, got {seed!r}")
        self.config = config
        self.seed = int(seed) % 2**64  # SeedSequence wants a non-negative entropy word
        self._base = _Compiled(config)
        self._overrides: dict[str, LinkConfig] = {}
        self._effective: dict[tuple[str, str], _Compiled] = {}
        self._partitioned: set[str] = set()
        self._links: dict[tuple[str, str], _Link] = {}
        self.sent = 0
        self.delivered = 0
        self.dropped = 0
        self.dropped_range = 0
        self.dropped_loss = 0
        self.dropped_partition = 0

    # ---------------------------------------------------------------- faults

    def set_override(self, agent_ids: Iterable[str] | str, config: LinkConfig | None) -> None:
        """Degrade (or with None, restore) every link touching these agents."""
        for a in _as_ids(agent_ids):
            if config is None:
                self._overrides.pop(a, None)
            else:
                self._overrides[a] = config
        self._effective.clear()

    def override_of(self, agent_id: str) -> LinkConfig | None:
        return self._overrides.get(agent_id)

    def partition(self, agent_ids: Iterable[str] | str) -> None:
        """Isolate agents: links to or from them drop everything until healed."""
        self._partitioned.update(_as_ids(agent_ids))

    def heal(self, agent_ids: Iterable[str] | str | None = None) -> None:
        """End the isolation of these agents (None: of every agent)."""
        if agent_ids is None:
            self._partitioned.clear()
        else:
            self._partitioned.difference_update(_as_ids(agent_ids))

    def is_partitioned(self, agent_id: str) -> bool:
        return agent_id in self._partitioned

    def link_config(self, sender: str, receiver: str) -> LinkConfig:
        """The configuration that applies to the link sender → receiver."""
        a, b = self._overrides.get(sender), self._overrides.get(receiver)
        if a is None and b is None:
            return self.config
        if a is None or b is None:
            return a or b  # type: ignore[return-value]
        return a.worse(b)

    # ---------------------------------------------------------------- hot path

    def decide(self, sender: str, receiver: str, t_send: float, distance: float) -> float | None:
        """Delivery time of one message on sender → receiver, or None if dropped.

        ``distance``: sender–receiver distance (m) at ``t_send`` (s).
        """
        self.sent += 1
        part = self._partitioned
        if part and (sender in part or receiver in part):
            self.dropped += 1
            self.dropped_partition += 1
            return None
        if self._overrides:
            c = self._effective.get((sender, receiver))
            if c is None:
                c = self._effective[(sender, receiver)] = _Compiled(
                    self.link_config(sender, receiver))
        else:
            c = self._base
        if not distance <= c.range:  # also drops a NaN distance
            self.dropped += 1
            self.dropped_range += 1
            return None
        if not c.stochastic:
            self.delivered += 1
            return t_send + c.delay
        link = self._links.get((sender, receiver))
        if link is None:
            link = self._new_link(sender, receiver)
        i = link.i
        if i >= len(link.buf):
            link.buf = link.rng.random(_BLOCK).tolist()  # plain floats: no numpy per call
            i = 0
        buf = link.buf
        link.i = i + _STRIDE
        lost = buf[i] < c.loss
        if c.burst:
            if link.bad:
                if buf[i + 1] < c.p_bg:
                    link.bad = False
            elif buf[i + 1] < c.p_gb:
                link.bad = True
            if buf[i + 2] < (c.bad_loss if link.bad else c.good_loss):
                lost = True
        if lost:
            self.dropped += 1
            self.dropped_loss += 1
            return None
        self.delivered += 1
        return t_send + c.delay + c.jitter * buf[i + 3]

    def _new_link(self, sender: str, receiver: str) -> _Link:
        ss = np.random.SeedSequence([self.seed, _DOMAIN, stable_hash(sender),
                                     stable_hash(receiver)])
        link = self._links[(sender, receiver)] = _Link(np.random.Generator(np.random.PCG64(ss)))
        return link

    def counters(self) -> dict[str, int]:
        return {"sent": self.sent, "delivered": self.delivered, "dropped": self.dropped,
                "dropped_range": self.dropped_range, "dropped_loss": self.dropped_loss,
                "dropped_partition": self.dropped_partition}


class DelayLine:
    """Messages in flight, released at their delivery time.

    A heap of (deliver_at, push counter, item): items due at the same time come
    out in push order, so delivery order is deterministic. ``eps`` (s) absorbs
    float rounding when delivery times are compared with step times such as
    ``k * dt`` (0.1 + 0.05 is not 0.15 in binary).
    """

    def __init__(self, eps: float = 1e-9) -> None:
        self.eps = eps
        self._heap: list[tuple[float, int, Any]] = []
        self._n = 0

    def push(self, at: float, item: Any) -> None:
        if not math.isfinite(at):
            raise ValueError(f"delivery time must be finite, got {at}")
        heapq.heappush(self._heap, (at, self._n, item))
        self._n += 1

    def pop_due(self, now: float) -> list[Any]:
        """Every item with deliver_at <= now (+eps), earliest first."""
        heap, out, limit = self._heap, [], now + self.eps
        while heap and heap[0][0] <= limit:
            out.append(heapq.heappop(heap)[2])
        return out

    def next_time(self) -> float | None:
        """When the next item is due, or None when empty."""
        return self._heap[0][0] if self._heap else None

    def clear(self) -> None:
        self._heap.clear()

    def __len__(self) -> int:
        return len(self._heap)

"""The fault schedule of a scenario, expanded into timed events.

A fault with a ``duration`` is undone after that long (pause → resume,
partition → heal, degrade → back to the scenario's channel). The in-process
simulator models each event; ``zfleet run`` applies real signals and real
message blocking at the same simulated times.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from world.channel import LinkConfig

UNDO = {"pause": "resume", "partition": "heal", "degrade": "restore"}
# The faults on processes: zfleet run's launcher applies them with real signals;
# the world applies the rest (link faults) itself.
PROCESS_FAULTS = ("kill", "pause", "resume", "restart")


@dataclass(frozen=True, slots=True)
class FaultEvent:
    at: float  # s, simulated time
    kind: str  # kill | pause | resume | restart | partition | heal | degrade | restore
    targets: tuple[str, ...]
    channel: dict[str, Any] | None = None  # degrade only
    origin: int = -1  # index of the scenario fault it comes from

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"at": round(self.at, 6), "kind": self.kind,
                             "targets": list(self.targets)}
        if self.channel is not None:
            d["channel"] = dict(self.channel)
        return d


def expand(faults: Iterable[Any]) -> list[FaultEvent]:
    """Scenario faults → events sorted by time (stable for equal times)."""
    events: list[FaultEvent] = []
    for k, f in enumerate(faults):
        targets = tuple(f.targets)
        events.append(FaultEvent(float(f.at), f.kind, targets, f.channel, k))
        if f.duration is not None and f.kind in UNDO:
            undo_at = float(f.at) + float(f.duration)
            events.append(FaultEvent(undo_at, UNDO[f.kind], targets, None, k))
    events.sort(key=lambda e: e.at)
    return events


class FaultClock:
    """Hands out the events that are due, in order."""

    def __init__(self, faults: Iterable[Any]) -> None:
        self.events = expand(faults)
        self._next = 0
        self.applied: list[dict[str, Any]] = []

    def due(self, t: float) -> list[FaultEvent]:
        out = []
        while self._next < len(self.events) and self.events[self._next].at <= t + 1e-9:
            out.append(self.events[self._next])
            self._next += 1
        return out

    def mark(self, event: FaultEvent, t: float, **info: Any) -> None:
        d = event.as_dict()
        d["applied_at"] = round(t, 6)
        d.update(info)
        self.applied.append(d)


def degraded_link(channel: Any, overrides: dict[str, Any] | None,
                  default_range: float) -> LinkConfig:
    """The link a ``degrade`` fault installs: the scenario's channel with the
    fault's fields replaced (a burst given as a table)."""
    base = {f: getattr(channel, f) for f in ("delay", "jitter", "loss", "burst", "range")}
    base.update(overrides or {})
    return LinkConfig.from_channel(_Attrs(base), default_range)


class _Attrs:
    """Attribute view of a dict, for LinkConfig.from_channel."""

    def __init__(self, d: dict[str, Any]) -> None:
        for k, v in d.items():
            if k == "burst" and isinstance(v, dict):
                v = _Attrs({"loss_good": 0.0, "loss_bad": 1.0, **v})
            setattr(self, k, v)

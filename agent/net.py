"""Zenoh plumbing shared by the agent and world processes: the command-line
flags of the zenoh-python examples, session configuration, and the bridge that
carries samples from Zenoh's threads into the asyncio loop.

Zenoh callbacks run on Zenoh threads; they must neither block nor call Zenoh.
The bridges here only copy the payload and schedule work on the loop with
``call_soon_threadsafe``; everything else (decoding, validation, the protocol)
runs on the loop.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import os
import re
import threading
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

log = logging.getLogger(__name__)

# Overrides applied to every session unless the user's config says otherwise.
# Multicast scouting fails in containers and CI: explicit endpoints instead.
# Messages here are at most a few kB: refuse anything far larger at the link.
DEFAULT_OVERRIDES: dict[str, Any] = {
    "scouting/multicast/enabled": False,
    "transport/link/rx/max_message_size": 65536,
    # Every zfleet message is REAL_TIME and express. With Zenoh's default of 2 batches
    # for that priority, the world's burst of observations and relayed states at
    # each period start outran a link's TX task, and DROP (1 ms wait) lost
    # observations: 0.2-0.7 % of periods at 20 agents on 2 cores, none with 16 (the
    # maximum). See deploy/zenoh/*.json5 for the same key.
    "transport/link/tx/queue/size/real_time": 16,
}


# Zenoh runs five tokio runtimes per process (rx with 2 worker threads, tx, acc, net,
# app), six workers in all. A zfleet process's traffic is a few small messages per
# period, and dozens of them share two cores: handing every runtime over to app's
# one worker cut deadline misses at 30 agent processes on 2 cores from 24-69 % to
# 5-36 % in paired runs, at no cost at 20 (0 % either way; docs/benchmarks.md). Zenoh
# reads this when a process first opens a session; a ZENOH_RUNTIME of the user's own
# wins.
ONE_THREAD_RUNTIME = ("(rx: (handover: app), acc: (handover: app), tx: (handover: app), "
                      "net: (handover: app))")


def one_thread_runtime() -> None:
    """Ask Zenoh for one worker thread in this process, unless $ZENOH_RUNTIME says else."""
    os.environ.setdefault("ZENOH_RUNTIME", ONE_THREAD_RUNTIME)


def positive(text: str) -> float:
    """argparse type: a finite number > 0 (seconds, time factors). A NaN timeout made
    every "waited long enough?" test false: the world started without its agents."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def speed_factor(text: str) -> float:
    """argparse type: the world's time factor, finite, > 0 and within what the wire
    carries (protocol.wire.MAX_CLOCK_SPEED): beyond it every clock message was
    refused as absurd, and the run died with a traceback."""
    from protocol.wire import MAX_CLOCK_SPEED

    v = positive(text)
    if v > MAX_CLOCK_SPEED:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_CLOCK_SPEED:g}, got {text!r}")
    return v


# Where a world started by hand listens, and where agents (and `zfleet health`) started
# by hand look for it, when nothing says otherwise: one host, no router, no scouting.
ONE_HOST_ENDPOINT = "tcp/127.0.0.1:7447"


def one_host_default(args: argparse.Namespace, *, listen: bool) -> None:
    """With no -l, -e, -c, $ZENOH_CONFIG, nor a --cfg of listen/ or connect/ keys:
    listen on (the world) or connect to (an agent, a health probe) ONE_HOST_ENDPOINT,
    so that `zfleet world` and `zfleet agent` in two terminals find each other.
    Anything given says otherwise."""
    if args.listen or args.connect or args.config or os.environ.get("ZENOH_CONFIG") or any(
            item.startswith(("listen/", "connect/")) for item in args.cfg):
        return
    (args.listen if listen else args.connect).append(ONE_HOST_ENDPOINT)


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    """The zenoh-python examples' flags (examples/common/common.py), same meaning."""
    g = p.add_argument_group("zenoh")
    g.add_argument("-m", "--mode", choices=["peer", "client", "router"], default=None,
                   help="zenoh session mode (default: peer)")
    g.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    g.add_argument("-c", "--config", default=None, metavar="FILE",
                   help="JSON5 zenoh config file (default: $ZENOH_CONFIG if set)")
    g.add_argument("--no-multicast-scouting", action="store_true",
                   help="disable multicast scouting (the default here; kept for familiarity)")
    g.add_argument("--multicast-scouting", action="store_true",
                   help="enable multicast scouting (off by default: it fails in containers)")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                   help="any zenoh config key with a JSON5 value, e.g. "
                        "'transport/link/tx/lease:3000' (repeatable)")


def zenoh_reason(e: Exception) -> str:
    """Zenoh's message without its Rust source location, on one line."""
    text = re.sub(r" at /\S+:\d+\.?", "", str(e))
    m = re.search(r'Json5Err\(Message \{ msg: "(.*?)", location', text, re.S)
    if m:  # the JSON5 parser's own words, without the Rust debug dress
        text = m.group(1).replace("\\n", " ").replace('\\"', '"').replace("-->", "at")
    text = re.sub(r"\s+", " ", text).strip()
    return text if len(text) <= 300 else text[:297] + "..."


def config_from_args(args: argparse.Namespace, *, default_mode: str = "peer"):
    """A ``zenoh.Config`` from the flags: file or $ZENOH_CONFIG, then our defaults
    for keys the file does not set, then the flags (flags win). A peer or client
    process also gets Zenoh's one-thread runtime (``one_thread_runtime``); a router
    keeps Zenoh's default threads, since it carries everyone's traffic."""
    import zenoh


    def insert(key: str, value: str, flag: str) -> None:
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError as e:
            raise ValueError(f"{flag}: {zenoh_reason(e)}") from None

    try:
        if args.config:
            where = f"--config {args.config}"
            conf = zenoh.Config.from_file(args.config)
            from_file = True
        elif os.environ.get("ZENOH_CONFIG"):
            where = f"$ZENOH_CONFIG={os.environ['ZENOH_CONFIG']}"
            conf = zenoh.Config.from_env()
            from_file = True
        else:
            conf = zenoh.Config()
            from_file = False
    except zenoh.ZError as e:
        raise ValueError(f"{where}: cannot use this zenoh config: {zenoh_reason(e)}") from None
    if not from_file:
        for key, value in DEFAULT_OVERRIDES.items():
            conf.insert_json5(key, json.dumps(value))
    mode = args.mode or (None if from_file else default_mode)
    if mode:
        insert("mode", json.dumps(mode), f"--mode {mode}")
    if args.connect:
        insert("connect/endpoints", json.dumps(args.connect), f"--connect {args.connect}")
    if args.listen:
        insert("listen/endpoints", json.dumps(args.listen), f"--listen {args.listen}")
    if args.multicast_scouting:
        conf.insert_json5("scouting/multicast/enabled", "true")
    elif args.no_multicast_scouting:
        conf.insert_json5("scouting/multicast/enabled", "false")
    for item in args.cfg:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"--cfg expects KEY:VALUE, got {item!r}")
        insert(key, value, f"--cfg {item}")
    # the mode as the session will see it, whichever of flag, --cfg or file set it
    if json.loads(conf.get_json("mode")) != "router":
        one_thread_runtime()
    return conf


class LatestBridge:
    """Zenoh callback → asyncio loop, keeping only the newest payload per key.

    Poses and states are idempotent and periodic: only the latest matters, so a
    slow loop coalesces instead of queueing (Zenoh's ``RingChannel(1)`` per key,
    without a thread per key). The callback holds a lock for a dict assignment
    only; one ``call_soon_threadsafe`` is scheduled per batch, not per sample.
    ``max_keys`` bounds memory against a flood of distinct keys: samples for
    new keys past it are dropped and counted.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop,
                 handler: Callable[[str, bytes], None], max_keys: int = 1024) -> None:
        self._loop = loop
        self._handler = handler
        self._max = max_keys
        self._lock = threading.Lock()
        self._pending: dict[str, bytes] = {}
        self._scheduled = False
        self.received = 0  # samples seen by the callback
        self.coalesced = 0  # samples overwritten before the loop got to them
        self.overflow = 0  # samples dropped because too many distinct keys were pending
        self.closed = False

    def callback(self, sample: Any) -> None:
        """The Zenoh handler (runs on a Zenoh thread)."""
        if self.closed:
            return
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        self.push(key, payload)

    def push(self, key: str, payload: bytes) -> None:
        schedule = False
        with self._lock:
            self.received += 1
            if key in self._pending:
                self.coalesced += 1
            elif len(self._pending) >= self._max:
                self.overflow += 1
                return
            self._pending[key] = payload
            if not self._scheduled:
                self._scheduled = True
                schedule = True
        if schedule:
            try:
                self._loop.call_soon_threadsafe(self._drain)
            except RuntimeError:  # loop closed during shutdown
                pass

    def flush(self) -> None:
        """Hand over what is pending now (call on the loop thread)."""
        self._drain()

    def _drain(self) -> None:
        with self._lock:
            batch = self._pending
            self._pending = {}
            self._scheduled = False
        for key, payload in batch.items():
            try:
                self._handler(key, payload)
            except Exception:  # a bad message must never kill the loop
                log.exception("handler failed for %s", key)


class QueueBridge:
    """Zenoh callback → asyncio loop, every sample in order, bounded.

    For streams where each message counts (the world's view of transmissions):
    at most ``maxlen`` samples wait; older ones are dropped and counted, so a
    flooding sender can neither block Zenoh's thread nor grow memory.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop,
                 handler: Callable[[Sequence[tuple[str, bytes]]], None],
                 maxlen: int = 10000) -> None:
        self._loop = loop
        self._handler = handler
        self._lock = threading.Lock()
        self._q: deque[tuple[str, bytes]] = deque(maxlen=maxlen)
        self._scheduled = False
        self.received = 0
        self.overflow = 0
        self.closed = False

    def callback(self, sample: Any) -> None:
        if self.closed:
            return
        self.push(str(sample.key_expr), sample.payload.to_bytes())

    def push(self, key: str, payload: bytes) -> None:
        schedule = False
        with self._lock:
            self.received += 1
            if len(self._q) == self._q.maxlen:
                self.overflow += 1
            self._q.append((key, payload))
            if not self._scheduled:
                self._scheduled = True
                schedule = True
        if schedule:
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        with self._lock:
            batch = list(self._q)
            self._q.clear()
            self._scheduled = False
        try:
            self._handler(batch)
        except Exception:
            log.exception("handler failed on a batch of %d", len(batch))


class EventBridge:
    """Zenoh callback → loop for rare events (liveliness): every one, in order."""

    def __init__(self, loop: asyncio.AbstractEventLoop,
                 handler: Callable[[str, bool], None]) -> None:
        self._loop = loop
        self._handler = handler
        self.closed = False

    def callback(self, sample: Any) -> None:
        if self.closed:
            return
        import zenoh

        alive = sample.kind == zenoh.SampleKind.PUT
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self._handler, str(sample.key_expr), alive)


def install_signal_handlers(loop: asyncio.AbstractEventLoop, stop: asyncio.Event) -> None:
    """SIGTERM (docker stop, our launcher) and SIGINT end the run cleanly."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):  # not the main thread
            pass

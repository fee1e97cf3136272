"""The Zenoh-thread → asyncio bridges, without Zenoh: threads stand in for
Zenoh's callback threads."""

from __future__ import annotations

import asyncio
import threading

from agent.net import LatestBridge, QueueBridge


async def test_latest_bridge_coalesces_per_key_under_load():
    loop = asyncio.get_running_loop()
    seen: dict[str, bytes] = {}
    calls = 0

    def handler(key: str, payload: bytes) -> None:
        nonlocal calls
        calls += 1
        seen[key] = payload

    bridge = LatestBridge(loop, handler, max_keys=64)
    n_threads, per_thread = 4, 5000

    def produce(tid: int) -> None:
        for i in range(per_thread):
            bridge.push(f"k{tid}", i.to_bytes(4, "big"))

    threads = [threading.Thread(target=produce, args=(t,)) for t in range(n_threads)]
    for t in threads:
        t.start()
    # The loop keeps running (and draining) while producers hammer the bridge.
    while any(t.is_alive() for t in threads):
        await asyncio.sleep(0.001)
    for t in threads:
        t.join()
    await asyncio.sleep(0.01)
    assert bridge.received == n_threads * per_thread
    # Only the newest value per key survives, and nothing is lost at the end.
    assert {k: int.from_bytes(v, "big") for k, v in seen.items()} == {
        f"k{t}": per_thread - 1 for t in range(n_threads)}
    assert calls + bridge.coalesced == bridge.received


async def test_latest_bridge_bounds_distinct_keys():
    loop = asyncio.get_running_loop()
    got = []
    bridge = LatestBridge(loop, lambda k, p: got.append(k), max_keys=10)
    for i in range(100):  # synchronous burst: the loop has not drained yet
        bridge.push(f"key/{i}", b"x")
    await asyncio.sleep(0.01)
    assert len(got) == 10 and bridge.overflow == 90


async def test_latest_bridge_survives_a_failing_handler():
    loop = asyncio.get_running_loop()
    got = []

    def handler(key: str, payload: bytes) -> None:
        if payload == b"bad":
            raise ValueError("boom")
        got.append(payload)

    bridge = LatestBridge(loop, handler)
    bridge.push("a", b"bad")
    bridge.push("b", b"good")
    await asyncio.sleep(0.01)
    assert got == [b"good"]


async def test_queue_bridge_keeps_order_and_drops_oldest_when_full():
    loop = asyncio.get_running_loop()
    got: list[tuple[str, bytes]] = []
    bridge = QueueBridge(loop, got.extend, maxlen=100)
    for i in range(150):
        bridge.push("k", bytes([i]))
    await asyncio.sleep(0.01)
    assert [p[0] for _, p in got] == list(range(50, 150))
    assert bridge.overflow == 50


async def test_closed_bridge_ignores_samples():
    loop = asyncio.get_running_loop()
    got = []
    bridge = LatestBridge(loop, lambda k, p: got.append(k))
    bridge.closed = True

    class S:
        key_expr = "k"

        class payload:
            @staticmethod
            def to_bytes():
                return b""

    bridge.callback(S())
    await asyncio.sleep(0.01)
    assert got == []

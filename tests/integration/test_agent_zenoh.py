"""An agent's subscriptions over real Zenoh: region scoping and every
rejection rule, counted at the agent's own subscriber."""

from __future__ import annotations

import asyncio
import math

import msgpack
import pytest
import zenoh

from agent.net import LatestBridge
from agent.process import Agent
from protocol import wire
from protocol.scenario import load_scenario
from tests.integration.conftest import zconf

FLEET = "zfleet"


def _state(sender="s1", seq=1, inc=7, t=0.0, x=0.0, y=0.0, **kw):
    return wire.State(sender, inc, seq, t, x, y, 0.0, 0.3, 0.0, kw.get("b", False), False)


@pytest.fixture
async def pair(endpoint):
    """An agent (its subscriptions only, no control loop) and a second session
    standing in for the world."""
    sc = load_scenario("circle")
    agent = Agent(sc, "a01")
    loop = asyncio.get_running_loop()
    sa = zenoh.open(zconf(listen=endpoint))
    sw = zenoh.open(zconf(connect=endpoint))
    agent._session = sa
    agent._rx_bridge = LatestBridge(loop, agent.on_rx)
    await asyncio.sleep(0.3)
    try:
        yield agent, sw
    finally:
        for s in agent._subs.values():
            s.undeclare()
        if agent._tx_pub is not None:
            agent._tx_pub.undeclare()
        sa.close()
        sw.close()


async def _settle(agent: Agent, n: int | None = None, timeout: float = 2.0) -> None:
    """Until the subscriber has seen ``n`` samples (or a short while if None)."""
    end = asyncio.get_running_loop().time() + (timeout if n is not None else 0.1)
    while asyncio.get_running_loop().time() < end:
        await asyncio.sleep(0.02)
        if n is not None and agent._rx_bridge.received >= n:
            break
    await asyncio.sleep(0.02)
    agent._rx_bridge.flush()
    agent.now += 0.05  # a control period passes: the per-sender rate limit refills


async def test_agent_receives_only_from_its_3x3_block(pair):
    agent, world = pair
    cell = agent.cell
    agent._move_to_cell(0.5 * cell, 0.5 * cell)  # cell (0, 0)
    await asyncio.sleep(0.3)  # subscriptions propagate
    sent_near = 0
    for k, (cx, cy) in enumerate([(c, d) for c in range(-3, 4) for d in range(-3, 4)]):
        sender = f"s{k}"
        key = wire.rx_key(FLEET, "a01", cx, cy, sender)
        world.put(key, wire.encode(_state(sender, x=cx * cell, y=cy * cell)))
        sent_near += max(abs(cx), abs(cy)) <= 1
    await _settle(agent, sent_near)
    assert agent._rx_bridge.received == sent_near == 9
    assert len(agent.heard) == 9
    # another receiver's copy never reaches us
    world.put(wire.rx_key(FLEET, "a02", 0, 0, "zz"), wire.encode(_state("zz")))
    await _settle(agent)
    assert "zz" not in agent.heard

    # move two cells east: the block moves with the agent
    agent._move_to_cell(2.5 * cell, 0.5 * cell)
    await asyncio.sleep(0.3)
    before = agent._rx_bridge.received
    world.put(wire.rx_key(FLEET, "a01", 3, 0, "far"), wire.encode(_state("far")))
    world.put(wire.rx_key(FLEET, "a01", -1, 0, "old"), wire.encode(_state("old")))
    await _settle(agent, before + 1)
    assert "far" in agent.heard and "old" not in agent.heard
    assert len(agent._subs) == 9


async def test_every_rejection_rule_is_counted_at_the_subscriber(pair):
    agent, world = pair
    agent._move_to_cell(0.1, 0.1)
    await asyncio.sleep(0.3)
    key = wire.rx_key(FLEET, "a01", 0, 0, "s1")
    good = wire.encode(_state("s1", seq=5))
    # (raw States: version, tag and the 14 fields of wire.State, only one thing wrong)
    bad = {
        "undecodable": [b"\xc1\xc1\xc1", good[:-3], msgpack.packb([[[[[[1]]]]]])],
        "too_large": [b"\x00" * 5000],
        "version": [msgpack.packb([99, 1, "s1", 7, 1, 0.0, 0, 0, 0, 0, 0, False, False, False,
                                   False, False])],
        "schema": [msgpack.packb([1, 1, "s1", 7, True, 0.0, 0, 0, 0, 0, 0, False, False, False,
                                  False, False]),
                   msgpack.packb([1, 42])],
        "non_finite": [msgpack.packb([1, 1, "s1", 7, 2, 0.0, math.nan, 0, 0, 0, 0, False,
                                      False, False, False, False])],
        "range": [msgpack.packb([1, 1, "s1", 7, 3, 0.0, 1e9, 0, 0, 0, 0, False, False, False,
                                 False, False])],
        "id_mismatch": [wire.encode(_state("s2", seq=9))],
    }
    for payloads in bad.values():
        for p in payloads:
            world.put(key, p)
            await _settle(agent)  # one at a time: the bridge keeps only the newest per key
    good = wire.encode(_state("s1", seq=5, t=agent.now))
    world.put(key, good)
    await _settle(agent)
    world.put(key, good)  # the same message again
    await _settle(agent)
    world.put(key, wire.encode(_state("s1", seq=6, inc=3, t=agent.now)))  # older incarnation
    await _settle(agent)
    r = agent.gate.rejects.as_dict()
    for reason, payloads in bad.items():
        assert r[reason] == len(payloads), (reason, r)
    assert r["replay"] == 1 and r["old_incarnation"] == 1
    assert "s1" in agent.heard  # the good one got through, nothing crashed
    # a flood from one key: more than the rate limit allows within one period
    fkey = wire.rx_key(FLEET, "a01", 0, 0, "s9")
    for i in range(40):
        agent.on_rx(fkey, wire.encode(_state("s9", seq=i + 1)))
    assert agent.gate.rejects.as_dict()["flood"] > 0


async def test_stale_states_are_rejected_not_used(pair):
    """What a resumed (SIGSTOPped) process may still flush: states about a moment
    long past. They are counted as stale and never reach the agent's picture."""
    agent, world = pair
    agent._move_to_cell(0.1, 0.1)
    await asyncio.sleep(0.3)
    agent.now = 20.0
    key = wire.rx_key(FLEET, "a01", 0, 0, "s7")
    world.put(key, wire.encode(_state("s7", seq=1, t=19.0)))  # 1 s old > stale_timeout
    await _settle(agent, 1)
    assert agent.gate.rejects.as_dict()["stale"] == 1 and "s7" not in agent.heard
    agent.now = 20.0
    world.put(key, wire.encode(_state("s7", seq=2, t=19.9)))
    await _settle(agent, 2)
    assert agent.heard["s7"].t == 19.9

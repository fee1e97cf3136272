"""The agent's wait for states still in flight when its observation arrives
(``Agent._await_deliveries``), without Zenoh: a stand-in bridge counts samples;
and its warm-up before the clock starts.

Here rather than in tests/unit because it measures the wall clock to the
millisecond, and `make test` runs tests/unit at idle priority beside the real-time
tests (tests/suite.sh): there a 1 ms wake-up came 20 ms late once."""

from __future__ import annotations

import asyncio
import time

from agent.process import _RX_WAIT, Agent
from protocol.scenario import load_scenario


class FakeBridge:
    def __init__(self) -> None:
        self.received = 0
        self.flushed = 0

    def flush(self) -> None:
        self.flushed += 1


def _agent(lockstep: bool = False) -> tuple[Agent, FakeBridge]:
    agent = Agent(load_scenario("circle"), "a01", lockstep=lockstep)
    bridge = FakeBridge()
    agent._rx_bridge = bridge
    agent._rx_base = 0  # as after a fresh fleet's first observation (0 delivered, 0 received)
    return agent, bridge


async def test_waits_for_states_put_before_the_observation():
    agent, bridge = _agent()
    bridge.received = 10
    loop = asyncio.get_running_loop()

    def arrive() -> None:
        bridge.received += 2

    loop.call_later(0.001, arrive)  # the two states the world counted come 1 ms late
    t0 = time.monotonic()
    await agent._await_deliveries(12)
    waited = time.monotonic() - t0
    assert bridge.received == 12 and bridge.flushed == 1
    assert waited < _RX_WAIT * agent.period  # it stopped when they were in
    assert agent._rx_base == 0


async def test_a_lost_state_is_waited_for_once_then_written_off():
    agent, bridge = _agent()
    bridge.received = 5
    t0 = time.monotonic()
    await agent._await_deliveries(6)  # one state never comes
    assert time.monotonic() - t0 >= _RX_WAIT * agent.period * 0.9
    assert agent._rx_base == 1
    # next period: two more delivered and received; the lost one is not waited for
    bridge.received = 7
    t0 = time.monotonic()
    await agent._await_deliveries(8)
    assert time.monotonic() - t0 < 0.002
    assert agent._rx_base == 1
    # the lost one turns up after all: it counts again
    bridge.received = 9
    await agent._await_deliveries(9)
    assert agent._rx_base == 0


async def test_a_surplus_does_not_stop_the_next_wait():
    agent, bridge = _agent()
    bridge.received = 6  # one more than the world counted (a stray sample)
    await agent._await_deliveries(5)
    assert agent._rx_base == -1
    loop = asyncio.get_running_loop()
    loop.call_later(0.001, lambda: setattr(bridge, "received", 8))
    t0 = time.monotonic()
    await agent._await_deliveries(7)  # two new states: both are waited for
    assert bridge.received == 8 and time.monotonic() - t0 < _RX_WAIT * agent.period


async def test_a_restarted_process_does_not_wait_for_its_predecessors_states():
    agent, bridge = _agent()
    agent._rx_base = None  # a new process; the world counted 500 for this id already
    t0 = time.monotonic()
    await agent._await_deliveries(500)
    assert time.monotonic() - t0 < 0.002 and agent._rx_base == 500
    loop = asyncio.get_running_loop()
    loop.call_later(0.001, lambda: setattr(bridge, "received", 3))
    await agent._await_deliveries(503)  # its own first three states are waited for
    assert bridge.received == 3 and agent._rx_base == 500


async def test_nothing_delivered_means_no_wait():
    agent, bridge = _agent()
    t0 = time.monotonic()
    await agent._await_deliveries(0)
    assert time.monotonic() - t0 < 0.002 and bridge.flushed == 0


async def test_lockstep_waits_far_longer_than_real_time():
    agent, bridge = _agent(lockstep=True)
    loop = asyncio.get_running_loop()
    loop.call_later(0.05, lambda: setattr(bridge, "received", 3))  # > _RX_WAIT of a period
    await agent._await_deliveries(3)
    assert bridge.received == 3 and agent._rx_base == 0


def test_warm_up_leaves_the_agents_own_state_alone():
    agent, _ = _agent()
    before = {s: getattr(agent.memory, s) for s in agent.memory.__slots__}
    agent._warm_up()
    assert {s: getattr(agent.memory, s) for s in agent.memory.__slots__} == before
    assert agent.seq == 0 and agent.steps == 0 and agent.misses == 0 and not agent.heard

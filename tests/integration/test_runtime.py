"""The world and agents in one event loop over real Zenoh sessions: lock-step
reproduces the simulator exactly, and bad control messages are counted."""

from __future__ import annotations

import asyncio

import pytest
import zenoh

from agent.process import Agent
from protocol import wire
from protocol.scenario import load_scenario
from tests.integration.conftest import zconf
from world.process import WorldProcess
from world.sim import simulate

OVERRIDES = ["sim.duration=12"]


async def _run(sc, endpoint, lockstep=True, speed=1.0, extra=None):
    world = WorldProcess(sc, lockstep=lockstep, speed=speed, start_timeout=20)
    stop = asyncio.Event()
    agents = [Agent(sc, a.id, world_timeout=20, speed=speed, lockstep=lockstep)
              for a in sc.class_a]
    wtask = asyncio.create_task(world.run(zconf(listen=endpoint), stop=stop))
    atasks = [asyncio.create_task(a.run(zconf(connect=endpoint), stop=stop)) for a in agents]
    if extra is not None:
        await extra(endpoint)
    async with asyncio.timeout(120):
        summary = await wtask
        codes = await asyncio.gather(*atasks)
    return summary, world, agents, codes


async def test_lockstep_equals_sim(endpoint):
    sc = load_scenario("circle", OVERRIDES)
    summary, _, agents, codes = await _run(sc, endpoint)
    ref = simulate(sc).summary
    assert codes == [0] * len(agents)  # every agent left when the world did
    assert summary["mode"] == "run" and ref["mode"] == "sim"
    for key in ("min_distance", "collisions", "violations", "converged", "per_agent"):
        assert summary[key] == ref[key], key
    assert summary["messages"]["sent"] == ref["messages"]["sent"] > 0
    assert summary["messages"]["delivered"] == ref["messages"]["delivered"] > 0
    assert summary["runtime"]["deadline_misses"] == 0
    assert summary["runtime"]["control_steps"] == ref["runtime"]["control_steps"]


async def test_world_counts_malformed_controls(endpoint):
    sc = load_scenario("circle", ["sim.duration=3"])

    async def rogue(ep):
        await asyncio.sleep(1.0)
        s = zenoh.open(zconf(connect=ep))
        # Its own key: on a real agent's key, that agent's next control would
        # overwrite the rogue payload in the world's latest-value slot first.
        key = wire.control_key(sc.net.fleet, "zz9")
        for payload in (b"\xff\x00garbage", b"\x00" * 5000,
                        wire.encode(wire.Control("a02", 1, 1, 0.0, 0.1, 0.0))):  # id mismatch
            s.put(key, payload)
            await asyncio.sleep(0.2)
        s.close()

    summary, *_ = await _run(sc, endpoint, extra=rogue, lockstep=False)
    by = summary["rejected_by_reason"]
    assert by.get("undecodable", 0) >= 1
    assert by.get("too_large", 0) >= 1
    assert by.get("id_mismatch", 0) >= 1
    assert summary["messages"]["rejected"] >= 3
    assert summary["collisions"] == 0


async def test_the_world_repeats_the_end_of_the_run_to_an_agent_that_missed_it(endpoint):
    """An agent whose link was down when the world said the run was over (a lease lost
    under 20 % loss, netns) waited --world-timeout (40 s) for a world that was gone. The
    world now says it again while any agent's token is there, for at most END_GRACE."""
    from protocol.scenario import parse_scenario
    from world.process import END_GRACE

    data = load_scenario("crossing").to_dict()
    data["agents"] = [{"id": "a00", "class": "A", "start": [0.0, 0.0, 0.0], "goal": [5.0, 0.0]}]
    data["sim"]["duration"] = 0.5
    sc = parse_scenario(data, "one-agent")
    world = WorldProcess(sc, start_timeout=20)
    stop = asyncio.Event()
    wtask = asyncio.create_task(world.run(zconf(listen=endpoint), stop=stop))
    loop = asyncio.get_running_loop()
    ended, summary = asyncio.Event(), asyncio.Event()

    def on_clock(sample):
        if not wire.decode(bytes(sample.payload), wire.Clock).running:
            loop.call_soon_threadsafe(ended.set)

    s = zenoh.open(zconf(connect=endpoint))
    try:
        # a stand-in agent: it is there (its token), but not listening to the clock
        token = s.liveliness().declare_token(wire.alive_key(sc.net.fleet, "a00"))
        done_sub = s.declare_subscriber(wire.summary_key(sc.net.fleet),
                                        lambda _s: loop.call_soon_threadsafe(summary.set))
        async with asyncio.timeout(30):
            await summary.wait()  # the run is over, and its end was said once, unheard
        clock_sub = s.declare_subscriber(wire.clock_key(sc.net.fleet), on_clock)
        async with asyncio.timeout(END_GRACE):
            await ended.wait()  # heard again
        assert not wtask.done()  # the world waits for its agents (at most END_GRACE)
        token.undeclare()
        async with asyncio.timeout(5):
            await wtask
        clock_sub.undeclare()
        done_sub.undeclare()
    finally:
        s.close()
        stop.set()


async def test_a_signalled_world_starts_its_clock_only_once_the_launcher_watches(endpoint):
    """A world started --signalled marks the robots of the scenario's process faults at
    their times; the launcher that applies them must be watching the clock first (a
    kill at 1 s was applied at 3.45 s under load when it was not). Without the
    launcher's token the world refuses after --start-timeout, saying why; with it, the
    run goes."""
    from protocol.scenario import parse_scenario
    from world.process import WorldError

    data = load_scenario("crossing").to_dict()
    data["agents"] = [{"id": "a00", "class": "A", "start": [0.0, 0.0, 0.0], "goal": [5.0, 0.0]}]
    data["sim"]["duration"] = 0.5
    data["faults"] = [{"at": 0.2, "kind": "kill", "targets": ["a00"]}]
    sc = parse_scenario(data, "one-agent")
    s = zenoh.open(zconf(connect=endpoint))
    try:
        agent = s.liveliness().declare_token(wire.alive_key(sc.net.fleet, "a00"))
        world = WorldProcess(sc, start_timeout=2, signalled=True)
        with pytest.raises(ExceptionGroup) as eg:  # from the world's TaskGroup
            async with asyncio.timeout(20):
                await world.run(zconf(listen=endpoint))
        assert eg.group_contains(WorldError, match="launcher")
        assert world.core.t == 0.0  # the clock never started
        launcher = s.liveliness().declare_token(wire.launcher_alive_key(sc.net.fleet))
        world = WorldProcess(sc, start_timeout=10, signalled=True)
        async with asyncio.timeout(30):
            summary = await world.run(zconf(listen=endpoint))
        assert summary["duration"] == pytest.approx(0.5)
        assert world.launcher_seen
        launcher.undeclare()
        agent.undeclare()
    finally:
        s.close()


async def test_a_world_whose_agents_never_appear_says_which_and_where(endpoint):
    """Multicast scouting is off: agents that do not --connect to the world are never
    seen. The world gives up after --start-timeout, naming them and its endpoints."""
    from world.process import WorldError

    sc = load_scenario("circle", ["sim.duration=1"])
    world = WorldProcess(sc, start_timeout=1, endpoints=endpoint)
    with pytest.raises(ExceptionGroup) as eg:
        async with asyncio.timeout(20):
            await world.run(zconf(listen=endpoint))
    assert eg.group_contains(WorldError, match=r"8 of 8 agents never appeared within 1 s: "
                                               r"a01, a02, .*" + endpoint.replace(".", r"\."))
    assert world.core.t == 0.0


async def test_a_world_that_cannot_write_its_outputs_still_ends_the_run(endpoint, tmp_path,
                                                                          monkeypatch):
    """Disk full at the end: the summary is still returned and published (zfleet world
    then prints it, exit 1), and the agents still hear that the run is over."""
    from world.core import WorldCore

    def full(self, out, summary, plots=True):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(WorldCore, "write_outputs", full)
    sc = load_scenario("circle", ["sim.duration=2"])
    world = WorldProcess(sc, lockstep=True, start_timeout=20)
    agents = [Agent(sc, a.id, world_timeout=20, lockstep=True) for a in sc.class_a]
    stop = asyncio.Event()
    wtask = asyncio.create_task(world.run(zconf(listen=endpoint), stop=stop,
                                          out=tmp_path / "run", plots=False))
    atasks = [asyncio.create_task(a.run(zconf(connect=endpoint), stop=stop)) for a in agents]
    async with asyncio.timeout(60):
        summary = await wtask
        codes = await asyncio.gather(*atasks)
    assert summary["scenario"] == "circle" and summary["runtime"]["control_steps"] > 0
    assert "No space left on device" in world.write_error
    assert codes == [0] * len(agents)

"""The world's presence log: when it saw an agent's liveliness token go and come back."""

from __future__ import annotations

from protocol import wire
from protocol.scenario import load_scenario
from world.process import WorldProcess


def test_presence_logs_departures_and_returns_in_simulated_time():
    sc = load_scenario("circle")
    w = WorldProcess(sc)
    key = wire.alive_key(sc.net.fleet, "a01")
    w.on_alive(key, True)  # first sight (start-up): not an event
    w.on_alive(wire.alive_key(sc.net.fleet, "a02"), True)
    assert w.presence == []
    w.now = 3.25
    w.on_alive(key, False)
    w.on_alive(key, False)  # a repeated delete is not a second departure
    w.now = 4.5
    w.on_alive(key, True)
    w.on_alive(key, True)  # nor a repeated put a second return
    w.on_alive(wire.alive_key(sc.net.fleet, "zz9"), False)  # not an agent of this scenario
    w.on_alive("garbage/key", False)  # not an alive key at all
    assert w.presence == [{"t": 3.25, "id": "a01", "event": "left"},
                          {"t": 4.5, "id": "a01", "event": "joined"}]
    assert w.alive == {"a01", "a02"}
    assert w._summary(1.0)["presence"] == w.presence


def test_only_a_signalled_world_counts_a_faulted_robot_as_stopped(caplog):
    """A world started on its own (by hand, in compose) cannot know whether anyone
    kills the robots its scenario names, so it counts their pairs as always, and says
    so; zfleet run's launcher, which signals them, starts it with --signalled."""
    import logging

    faults = ['faults=[{at = 2.0, kind = "kill", targets = ["a01"]},'
              '{at = 3.0, kind = "pause", targets = ["a02"], duration = 1.0},'
              '{at = 4.0, kind = "partition", targets = ["a03"]}]']
    sc = load_scenario("circle", faults)
    with caplog.at_level(logging.WARNING, logger="world.process"):
        alone = WorldProcess(sc)
    assert alone.process_faults.events == []
    assert "kill, pause" in caplog.text and "zfleet run" in caplog.text
    signalled = WorldProcess(sc, signalled=True)
    assert [(e.kind, e.at) for e in signalled.process_faults.events] == [
        ("kill", 2.0), ("pause", 3.0), ("resume", 4.0)]
    # the link faults are the world's own either way
    assert [e.kind for e in alone.faults.events] == ["partition"]
    # and the summary says which way the run counted them
    assert alone._summary(1.0)["process_faults"] == "unsignalled"
    assert signalled._summary(1.0)["process_faults"] == "signalled"
    assert WorldProcess(load_scenario("circle"))._summary(1.0)["process_faults"] is None

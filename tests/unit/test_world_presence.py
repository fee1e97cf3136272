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

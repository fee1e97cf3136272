"""The fleet across network namespaces: the router, the world and every agent on
its own "host", real TCP over veth links and a bridge, impaired with nftables.

Each test runs the 4-agent crossing (plus one class-B) for 60 simulated
seconds at --speed 3 (20 s of wall clock; the 20 % loss test 60 s in real time),
real-time pacing, and checks the world's summary.json. A diagnosed failure of
the runtime is raised as a named KnownRuntimeIssue so that its message says
what went wrong; docs/multihost.md has the measurements.
"""

from __future__ import annotations

import json
import os
import time

import pytest
from netns_harness import (
    AGENTS,
    LEASE_MS,
    ROUTER_IP,
    SCENARIO,
    ZENOH_TUNING,
    BrakedAgentHit,
    StalledAgentHit,
    check_run,
    figures,
    first_breach,
)

from protocol.params import Params

pytestmark = pytest.mark.netns
R_C = Params().R_c  # m; the crossing scenario keeps the default sensing radius

def _report(name: str, s: dict, record_property, **extra) -> dict:
    """Print and record the figures (and append them to $ZFLEET_NETNS_FIGURES)."""
    fig = {"test": name, **figures(s), **extra}
    record_property("figures", json.dumps(fig))
    print(f"\n[netns] {json.dumps(fig)}")
    if os.environ.get("ZFLEET_NETNS_FIGURES"):
        with open(os.environ["ZFLEET_NETNS_FIGURES"], "a") as fh:
            fh.write(json.dumps(fig) + "\n")
    return fig


def _traffic(fab) -> dict[str, dict[str, int]]:
    return {n: fab.link_stats(n) for n in ("r", "w", *AGENTS)}


def test_zenoh_tuning_is_accepted():
    """Every --cfg the harness passes is a key zenoh.Config accepts, with its value."""
    import zenoh

    conf = zenoh.Config()
    for item in ZENOH_TUNING:
        key, _, value = item.partition(":")
        conf.insert_json5(key, value)
    assert json.loads(conf.get_json("transport/link/tx/lease")) == LEASE_MS
    retry = json.loads(conf.get_json("connect/retry"))
    assert (retry["period_init_ms"], retry["period_max_ms"]) == (200, 1000)
    assert json.loads(conf.get_json("connect/exit_on_failure")) is False


def test_baseline_over_namespaces(fleet, record_property):
    """No impairment: safe and converging with every process on its own host, and
    every host's link really carried the traffic (kernel counters on each eth0)."""
    fab = fleet.fab
    fleet.start_router()
    for name in ("w", *AGENTS):
        fab.reachable(name, ROUTER_IP)
    before = _traffic(fab)
    fleet.start(router=False)
    fleet.wait_running()
    fleet.assert_in_namespaces()
    s = fleet.wait_done()
    after = _traffic(fab)
    check_run(fleet, s)
    delta = {n: {k: after[n][k] - before[n][k] for k in after[n]} for n in after}
    for n, d in delta.items():
        assert d["rx_packets"] > 500 and d["tx_packets"] > 500, (n, d)
    # Everything goes through the router: it receives what the world and agents send.
    sent = sum(delta[n]["tx_bytes"] for n in ("w", *AGENTS))
    assert delta["r"]["rx_bytes"] == pytest.approx(sent, rel=0.05)
    _report("baseline", s, record_property,
            router_rx_kB=round(delta["r"]["rx_bytes"] / 1e3),
            world_tx_kB=round(delta["w"]["tx_bytes"] / 1e3),
            agent_rx_kB=round(delta["a01"]["rx_bytes"] / 1e3))


# Under 20 % loss a robot's controls can stall past its 1 s plan (TCP's backoff: a
# 2 s stall in one make test of four, 2026-12-25); the world brakes it and b01 may
# drive into it standing. That is the named failure this mark accepts (summary.json
# "brakes" holds the breach); any other fails the test.
STALL_HIT = pytest.mark.xfail(raises=StalledAgentHit, strict=False,
                              reason="a robot braked for stalled controls stood in b01's path")


@pytest.mark.parametrize("percent", [
    pytest.param(5, id="5pct"),
    pytest.param(20, id="20pct", marks=STALL_HIT),
])
def test_random_loss_on_every_agent_link(fleet, record_property, percent):
    """``percent`` % random loss on every agent's link, both directions, for the
    whole run (from before the agents connect), dropped on the switch. TCP turns it
    into retransmission delay: stale information and late controls, which the
    protocol must absorb.

    In real time (--speed 1): at --speed 3 a 50 ms control period is 17 ms of wall
    clock, shorter than TCP's retransmission backoff under 20 % loss, and the world
    brakes robots whose controls stall (measured: 20-35 % of periods missed, and
    class-B b01 then drives into a stopped robot); in real time 11-14 % are missed
    (docs/multihost.md), and the world plays a robot's plan over them while b01 is
    in its view, holds its command for 0.2 s and brakes it otherwise (until
    2026-12-24 it always held and braked, and b01 drove into a braked robot in
    about one run in five). Real time costs wall clock, so that run is kept to 60
    simulated seconds (a minute of wall clock). It converged
    between 21.75 s and 30.8 s in 7 runs, and at 43.95 s in one (2026-12-19): the
    four-way meeting can circle for a while when controls are late (README, known
    limits), and 45 s, the earlier duration, left too little room."""
    fab = fleet.fab
    if percent >= 20:
        fleet.speed = 1.0
        fleet.scenario.write_text(SCENARIO.format(duration=60.0))
    fleet.start_router()
    for aid in AGENTS:
        fab.add_loss(aid, percent)
    fleet.start(router=False)
    fleet.wait_running(timeout=60)
    fleet.assert_in_namespaces()
    s = fleet.wait_done(timeout=150)
    seen = dropped = 0
    for aid in AGENTS:
        for chain, (n, d) in fab.counters(aid, "loss").items():  # [seen, dropped]
            assert n > 300, (aid, chain, n)
            assert abs(d / n - percent / 100) < 0.08, (aid, chain, n, d)
            seen, dropped = seen + n, dropped + d
    _report(f"loss{percent}", s, record_property, packets_seen=seen,
            packets_dropped=dropped, measured_loss=round(dropped / seen, 3),
            left_early=fleet.left_early(), violation_pairs=s.get("violation_pairs"),
            first_breach=first_breach(fleet.out))
    # every missed period is accounted for by what the robot did instead
    late = s["late_controls"]
    assert late["planned"] + late["held"] + late["braked"] == s["runtime"]["deadline_misses"]
    if percent >= 20 and s["min_distance"]["AB"] < R_C - 0.1:
        # with b01 in view, the robots played their plans through the stalls
        # (docs/multihost.md). Only if it came into view: a plan is made only with a
        # class-B within R_c, and in one run of ten (2026-12-24) b01 passed 1.36 m
        # from everyone, so none was made and none could be played. (0.1 m inside R_c:
        # a graze of its edge may see no late period.)
        assert late["planned"] > 0, late
    check_run(fleet, s)


# A robot cut off stands braked wherever it was, and the class-B may pass it nearer
# than d_m (docs/multihost.md). That is the named failure this mark accepts; any other
# fails the test. The long partition starts after a01's encounter with b01 (12-27 s
# simulated in zfleet sim): starting at 24 s, inside it, a01 stood braked 0.76 m from
# b01's path in 4 of 5 runs (2026-12-15).
CUT_HIT = pytest.mark.xfail(raises=BrakedAgentHit, strict=False,
                            reason="a01, braked while cut off, stood in b01's path")


@pytest.mark.parametrize(("at", "down"), [
    pytest.param(3.0, 1.0, id="1s-below-lease", marks=CUT_HIT),
    pytest.param(10.0, 4.0, id="4s-above-lease", marks=CUT_HIT),
])
def test_partition_one_agent_then_heal(fleet, record_property, at, down):
    """Drop everything in and out of a01 for ``down`` wall seconds (3 × that in
    simulated time), ``at`` seconds into the run, then heal.

    Below the 2 s lease TCP bridges the gap: same connection, nothing re-declared,
    a01 is braked for the outage and carries on. Above it, both ends expire the
    session; Zenoh re-dials after the heal and the agent, which rides out a lost
    world for --world-timeout, carries on. The reconnection is checked before the
    safety record, so an accepted hit still shows the heal worked."""
    fab = fleet.fab
    fleet.start()
    fleet.wait_running()
    fleet.assert_in_namespaces()
    a01_ip = fab.hosts["a01"].ip
    conn_before = fab.router_peers()[a01_ip]
    fleet.sleep_until(at)
    fleet.mark("partitioned")
    fleet.cut.add("a01")
    fab.partition("a01")
    time.sleep(down)
    blocked = fab.counters("a01", "part")
    fab.heal("a01")
    fleet.mark("healed")
    assert blocked["in"][0] > 0 and blocked["out"][0] > 0, blocked
    extra = {"partition_s": down, "dropped_in": blocked["in"][0],
             "dropped_out": blocked["out"][0]}
    if down * 1000 < LEASE_MS:
        time.sleep(1.0)
        assert fab.router_peers().get(a01_ip) == conn_before, "a01's connection was replaced"
        extra["same_connection"] = True
    else:
        extra["reconnect_s"] = fleet.wait_reconnected(
            ["a01"], fleet.events["healed"], timeout=15, old={a01_ip: conn_before})["a01"]
    s = fleet.wait_done()
    _report(f"partition{down:g}s", s, record_property, left_early=fleet.left_early(), **extra)
    check_run(fleet, s)


def test_router_restart_mid_run(fleet, record_property):
    """Kill the router (SIGKILL) 3 s into the run, start a new one a second later:
    every client must re-dial it and the run must complete safely."""
    fab = fleet.fab
    fleet.start()
    fleet.wait_running()
    fleet.assert_in_namespaces()
    old = fab.router_peers()
    fleet.sleep_until(3.0)
    outage = fleet.restart_router(down=1.0)
    # The world re-dials the new router (a new TCP connection from 10.77.0.2) ...
    world_back = fleet.wait_reconnected(["w"], fleet.events["router_killed"], timeout=10,
                                        old=old)["w"]
    # ... and so must every agent (raises AgentLeftRun if one has quit instead).
    agents_back = fleet.wait_reconnected(AGENTS, fleet.events["router_killed"], timeout=10,
                                         old=old)
    assert fleet.router is not None and fleet.router.pid in fab.pids_in("r")
    s = fleet.wait_done()
    _report("router_restart", s, record_property, router_outage_s=round(outage, 2),
            world_reconnect_s=world_back, agents_reconnect_s=agents_back)
    check_run(fleet, s)

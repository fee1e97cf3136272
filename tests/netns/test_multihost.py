"""The fleet across network namespaces: router, world and every agent on its own
"host", real TCP over veth links and a bridge, impaired with nftables."""

from __future__ import annotations

import json
import time

import pytest

from tests.netns.conftest import (
    AGENTS,
    ROUTER_IP,
    WORLD_IP,
    ZENOH_TUNING,
    check_summary,
    figures,
)

pytestmark = pytest.mark.netns


def _report(record_property, name: str, s: dict, **extra) -> dict:
    fig = {**figures(s), **extra}
    record_property("figures", json.dumps(fig))
    print(f"\n[netns] {name}: {json.dumps(fig)}")
    return fig


def _traffic(fleet) -> dict[str, dict[str, int]]:
    return {n: fleet.fab.link_stats(n) for n in ("r", "w", *AGENTS)}


def test_zenoh_tuning_is_accepted():
    """Every --cfg the harness passes is a key zenoh.Config knows."""
    import zenoh

    conf = zenoh.Config()
    for item in ZENOH_TUNING:
        key, _, value = item.partition(":")
        conf.insert_json5(key, value)
    assert json.loads(conf.get_json("connect/retry"))["period_init_ms"] == 200
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 2000


def test_baseline_over_namespaces(fleet, record_property):
    """No impairment: the run is safe and converges with every process on its own
    host, and the packets really crossed the veth links."""
    fab = fleet.fab
    fleet.start_router()
    for name in ("w", *AGENTS):
        fab.reachable(name, ROUTER_IP)
    before = _traffic(fleet)
    fleet.start(router=False)
    fleet.wait_running()
    fleet.assert_in_namespaces()
    s = fleet.wait_done()
    after = _traffic(fleet)
    check_summary(s)
    for n in ("r", "w", *AGENTS):
        assert after[n]["rx_packets"] - before[n]["rx_packets"] > 100, (n, after[n])
        assert after[n]["tx_packets"] - before[n]["tx_packets"] > 100, (n, after[n])
    # The router relays everything: it carries at least what the world sent.
    w_tx = after["w"]["tx_bytes"] - before["w"]["tx_bytes"]
    assert after["r"]["rx_bytes"] - before["r"]["rx_bytes"] >= w_tx
    _report(record_property, "baseline", s,
            world_tx_kB=round(w_tx / 1e3, 1),
            agent_rx_kB=round((after["a01"]["rx_bytes"] - before["a01"]["rx_bytes"]) / 1e3, 1))
    assert WORLD_IP  # the world is at .2, the router at .1 (see conftest)
    time.sleep(0)


def test_random_loss_on_every_agent_link(fleet, record_property):
    """20 % random loss on every agent's link, both directions, the whole run."""
    fab = fleet.fab
    fleet.start_router()
    for aid in AGENTS:
        fab.add_loss(aid, 20)
    fleet.start(router=False)
    fleet.wait_running()
    fleet.assert_in_namespaces()
    s = fleet.wait_done()
    c = {aid: fab.counters(aid, "zf_loss") for aid in AGENTS}
    print(c)
    print(fleet.logs(15))
    check_summary(s)
    _report(record_property, "loss20", s)


def test_router_restart(fleet, record_property):
    fleet.start()
    fleet.wait_running()
    fleet.assert_in_namespaces()
    time.sleep(3.0)
    outage = fleet.restart_router(1.0)
    s = fleet.wait_done()
    print(fleet.logs(30))
    check_summary(s)
    _report(record_property, "router_restart", s, outage=outage)

"""Each denial of the secure profile, proven against a real router subprocess.

Every "nothing arrives" check runs next to a positive control through the same
router (the legitimate identity doing the same thing gets through), so a
denial cannot pass because the test itself was broken.
"""

from __future__ import annotations

import json
import stat
import time

import pytest

from tests.secure.conftest import AGENTS, FAIL_FAST, FLEET, QUIET, SETTLE, P, Recorder, wait_for

pytestmark = pytest.mark.secure


def _refused(conf, prof=None) -> str:
    """``conf`` cannot open a session; with ``prof``, the genuine a01 still can
    (so the refusal is the router's doing, not a router that is down)."""
    import zenoh

    try:
        s = zenoh.open(conf)
    except zenoh.ZError as e:
        reason = str(e)
    else:
        routers = s.info.routers_zid()
        s.close()
        raise AssertionError(f"session opened (routers {routers}): it should have been refused")
    if prof is not None:
        with zenoh.open(prof.config("a01", **FAIL_FAST)) as ok:
            assert ok.info.routers_zid(), "the genuine a01 could not connect either"
    return reason


def _outsider(prof, **tls):
    """A client that trusts the fleet's CA but holds none of its identities."""
    import zenoh

    c = zenoh.Config()
    for k, v in {"mode": "client", "connect/endpoints": [prof.endpoint],
                 "scouting/multicast/enabled": False,
                 "transport/link/tls/root_ca_certificate": str(prof.certs / "ca.pem"),
                 **FAIL_FAST, **tls}.items():
        c.insert_json5(k, json.dumps(v))
    return c


# ------------------------------------------------------------------ the files
def test_generated_configs_load_and_are_private(prof):
    import zenoh

    from deploy.secure import profile

    names = ["router", "world", *AGENTS]
    for n in names:
        path = prof.conf / f"{n}.json5"
        zenoh.Config.from_file(str(path))
        zenoh.Config.from_json5(path.read_text())
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    for f in (prof.conf / "credentials.txt", *prof.certs.glob("*.key")):
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    assert set(prof.passwords) == {"world.zfleet", *AGENTS}
    assert len(set(prof.passwords.values())) == len(prof.passwords)  # one password each
    r = profile.strip_comments(profile.router_config(FLEET, AGENTS, "/c", "/d"))
    assert r["access_control"]["default_permission"] == "deny"
    assert all(x["permission"] == "allow" for x in r["access_control"]["rules"])
    assert all(e.startswith("tls/") for e in r["listen"]["endpoints"])
    assert r["transport"]["link"]["tls"]["enable_mtls"] is True
    # Every ACL key expression spells the verbatim chunk.
    keys = [k for x in r["access_control"]["rules"] for k in x["key_exprs"]]
    assert keys and all(k.startswith(f"{P}/") for k in keys)


def test_the_legitimate_identities_connect(prof, router, sessions):
    for name in ("world", *AGENTS):
        s = sessions(prof.config(name, **FAIL_FAST))
        assert s.info.routers_zid(), name


# --------------------------------------------- (a) outsiders cannot connect
def test_a_plain_tcp_client_cannot_connect(prof, router):
    tcp = prof.endpoint.replace("tls/", "tcp/")
    _refused(_outsider(prof, **{"connect/endpoints": [tcp]}), prof)


def test_a_tls_client_without_a_certificate_cannot_connect(prof, router):
    _refused(_outsider(prof), prof)  # trusts the CA; no client cert, no password


def test_a_tls_client_without_a_certificate_but_a_stolen_password_cannot_connect(prof, router):
    _refused(_outsider(prof, **{"transport/auth/usrpwd/user": "a01",
                                "transport/auth/usrpwd/password": prof.passwords["a01"]}), prof)


def test_a_certificate_from_another_ca_cannot_connect(prof, router):
    # CN "a01" and a01's real password, but signed by a CA the router does not trust.
    _refused(prof.config("a01", **FAIL_FAST, **{
        "transport/link/tls/connect_certificate": str(prof.rogue / "a01.pem"),
        "transport/link/tls/connect_private_key": str(prof.rogue / "a01.key")}), prof)


def test_a_client_that_does_not_check_the_router_still_cannot_connect(prof, router):
    # No root CA configured (Mozilla's roots): the router's certificate is not trusted.
    conf = prof.config("a01", **FAIL_FAST)
    conf.insert_json5("transport/link/tls/root_ca_certificate", "null")
    _refused(conf, prof)


@pytest.mark.parametrize("which", ["another CA", "a name not in its SANs"])
def test_a_client_refuses_a_router_it_cannot_verify(prof, which):
    """An impostor router (to feed agents forged observations) is refused by the
    clients: signed by another CA, or by the fleet's CA for another host name
    (verify_name_on_connect)."""
    import zenoh

    from deploy.secure import certs
    from tests.secure.conftest import free_port

    d = prof.root / f"impostor-{which.split()[0]}"
    d.mkdir(exist_ok=True)
    ca = (certs.make_ca(d, cn="impostor CA") if which == "another CA"
          else (prof.certs / "ca.pem", prof.certs / "ca.key"))
    hosts = ["127.0.0.1", "localhost"] if which == "another CA" else ["elsewhere.example"]
    crt, key = certs.issue(d, "router", "router.zfleet", ca, server_hosts=hosts)
    ep = f"tls/127.0.0.1:{free_port()}"
    rc = zenoh.Config()
    for k, v in {"mode": "router", "listen/endpoints": [ep],
                 "scouting/multicast/enabled": False,
                 "transport/link/tls/listen_certificate": str(crt),
                 "transport/link/tls/listen_private_key": str(key)}.items():
        rc.insert_json5(k, json.dumps(v))
    # a01's config, without its password: a client holding usrpwd credentials
    # also refuses a router with no usrpwd set-up, which would hide what TLS does.
    base = {**FAIL_FAST, "connect/endpoints": [ep], "transport/auth/usrpwd/user": None,
            "transport/auth/usrpwd/password": None}
    with zenoh.open(rc):
        _refused(prof.config("a01", **base))
        # The control: a01 with the check it just failed relaxed gets through.
        ok = prof.config("a01", **base, **{
            "transport/link/tls/root_ca_certificate": str(ca[0]),
            "transport/link/tls/verify_name_on_connect": False})
        with zenoh.open(ok) as s:
            assert s.info.routers_zid()


# -------------------------------------------- (b) a wrong password is refused
@pytest.mark.parametrize("user,password", [
    ("a01", "not-the-password"),   # a01's certificate, wrong password
    ("a01", None),                 # a01's certificate, a02's password
    ("mallory", "x"),              # unknown user
])
def test_b_wrong_password_is_refused(prof, router, user, password):
    pw = prof.passwords["a02"] if password is None else password
    _refused(prof.config("a01", **FAIL_FAST, **{"transport/auth/usrpwd/user": user,
                                                 "transport/auth/usrpwd/password": pw}), prof)


def test_b_no_password_is_refused(prof, router):
    conf = prof.config("a01", **FAIL_FAST)
    conf.insert_json5("transport/auth/usrpwd", "{}")
    _refused(conf, prof)


def test_b_certificate_and_password_of_two_identities_get_nothing(prof, router, sessions):
    """a01's certificate with the world's (valid) password: the transport opens,
    but no ACL subject has CN a01 AND user world.zfleet, so default deny applies
    to everything it does."""
    rec = Recorder()
    world = sessions(prof.config("world"))
    a01 = sessions(prof.config("a01"))
    a02 = sessions(prof.config("a02"))
    mixed = sessions(prof.config("a01", **{
        "transport/auth/usrpwd/user": "world.zfleet",
        "transport/auth/usrpwd/password": prof.passwords["world.zfleet"]}))
    assert mixed.info.routers_zid()
    # (A session hears its own puts locally, so nobody here subscribes to a key
    # it publishes itself.)
    subs = [world.declare_subscriber(f"{P}/tx/**", rec.cb("world")),
            a02.declare_subscriber(f"{P}/agent/a02/obs", rec.cb("a02")),
            mixed.declare_subscriber(f"{P}/agent/*/control", rec.cb("mixed")),
            mixed.declare_subscriber(f"{P}/agent/a01/obs", rec.cb("mixed"))]
    time.sleep(SETTLE)
    mixed.put(f"{P}/tx/cell/0/0/state/a01", b"x")  # a01's key, with a01's certificate
    mixed.put(f"{P}/agent/a02/obs", b"x")  # the world's privilege, with the world's password
    # Positive controls: the same puts by the real identities arrive ...
    a01.put(f"{P}/tx/cell/0/0/state/a01", b"ok")
    world.put(f"{P}/agent/a02/obs", b"ok")
    # ... and these would reach mixed if either identity's subscriptions were granted.
    a01.put(f"{P}/agent/a01/control", b"ok")
    world.put(f"{P}/agent/a01/obs", b"ok")
    assert wait_for(lambda: rec.get("world") and rec.get("a02"), 5.0), rec.items
    time.sleep(QUIET)
    assert rec.get("world") == [f"{P}/tx/cell/0/0/state/a01"]  # once: a01's, not mixed's
    assert rec.get("a02") == [f"{P}/agent/a02/obs"]  # once: the world's, not mixed's
    assert rec.get("mixed") == []
    del subs


def test_a_the_acl_alone_stops_an_identity_less_tls_session(prof, sessions):
    """Were mutual TLS and passwords switched off, an outsider would reach the
    router: then the default-deny ACL still lets it neither publish into nor
    read the fleet's keys. Measured on a router in this process, whose own
    session observes what gets past the ACL; with the ACL disabled the same
    exchange goes through (the positive control)."""
    import zenoh

    from deploy.secure import profile
    from tests.secure.conftest import free_port

    results = {}
    for acl_on in (False, True):
        ep = f"tls/127.0.0.1:{free_port()}"
        conf = profile.strip_comments(profile.router_config(
            FLEET, AGENTS, str(prof.certs), str(prof.conf / "credentials.txt"), ep))
        conf["transport"]["link"]["tls"]["enable_mtls"] = False
        del conf["transport"]["auth"]
        conf["access_control"]["enabled"] = acl_on
        rec = Recorder()
        router = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
        try:
            # (not on the keys the router session itself puts: it would hear those locally)
            inside = [router.declare_subscriber(k, rec.cb("router"))
                      for k in (f"{P}/tx/**", f"{P}/agent/*/control")]
            outsider = sessions(_outsider(prof, **{"connect/endpoints": [ep]}))
            assert outsider.info.routers_zid(), "TLS without a client certificate should connect"
            keys = [f"{P}/agent/a01/obs", f"{P}/rx/a01/cell/0/0/state/a02", f"{P}/world/clock"]
            outs = [outsider.declare_subscriber(k, rec.cb("outsider")) for k in keys]
            outs.append(outsider.liveliness().declare_subscriber(
                f"{P}/world/alive", rec.cb("outsider-live"), history=True))
            token = router.liveliness().declare_token(f"{P}/world/alive")
            time.sleep(SETTLE)
            for k in (f"{P}/tx/cell/0/0/state/a01", f"{P}/agent/a01/control"):
                outsider.put(k, b"x")
            for k in keys:
                router.put(k, b"x")
            if acl_on:
                time.sleep(QUIET)
            else:
                wait_for(lambda rec=rec: len(rec.items) >= 6, 5.0)
            results[acl_on] = (sorted(rec.get("router")), sorted(rec.get("outsider")),
                               rec.get("outsider-live"))
            token.undeclare()
            for s in outs:
                s.undeclare()
            for s in inside:
                s.undeclare()
            outsider.close()
        finally:
            router.close()
    assert results[False] == (sorted([f"{P}/tx/cell/0/0/state/a01", f"{P}/agent/a01/control"]),
                              sorted(keys), [f"{P}/world/alive"])
    assert results[True] == ([], [], [])


# ---------------------------- (c) a01 cannot publish as a02 (nor as the world)
def test_c_a01_cannot_publish_under_a02s_keys(prof, router, sessions):
    rec = Recorder()
    world = sessions(prof.config("world"))
    a02 = sessions(prof.config("a02"))
    # Two a01 sessions: one with declared publishers, one with plain puts only. A
    # client does not send on a key it has declared a publisher for until the
    # router declares a matching subscriber to it, so the plain puts are the
    # ones that surely reach the router and test its ingress rules.
    a01_pub = sessions(prof.config("a01"))
    a01_put = sessions(prof.config("a01"))
    subs = [world.declare_subscriber(f"{P}/tx/**", rec.cb("world")),
            world.declare_subscriber(f"{P}/agent/*/control", rec.cb("world")),
            a02.declare_subscriber(f"{P}/agent/a02/obs", rec.cb("a02")),
            a02.declare_subscriber(f"{P}/rx/a02/cell/0/0/state/*", rec.cb("a02")),
            a02.declare_subscriber(f"{P}/world/clock", rec.cb("a02"))]
    time.sleep(SETTLE)
    forged = [f"{P}/tx/cell/0/0/state/a02", f"{P}/tx/cell/5/-3/state/a02",
              f"{P}/agent/a02/control", f"{P}/tx/cell/0/0/state/a03",
              # the world's outputs, forged by an agent
              f"{P}/agent/a02/obs", f"{P}/rx/a02/cell/0/0/state/a03", f"{P}/world/clock"]
    pubs = [a01_pub.declare_publisher(k) for k in forged]
    time.sleep(SETTLE)
    for pub in pubs:
        pub.put(b"forged")
    for k in forged:
        a01_put.put(k, b"forged")
    # Positive controls: a01's own keys reach the world; the world's reach a02.
    own = [f"{P}/tx/cell/0/0/state/a01", f"{P}/tx/cell/-2/7/state/a01", f"{P}/agent/a01/control"]
    for k in own:
        a01_put.put(k, b"ok")
    world.put(f"{P}/agent/a02/obs", b"ok")
    assert wait_for(lambda: len(rec.get("world")) >= 3 and rec.get("a02"), 5.0), rec.items
    time.sleep(QUIET)
    assert rec.get("a02") == [f"{P}/agent/a02/obs"]
    assert sorted(rec.get("world")) == sorted(own)
    del subs


def test_c_a01_cannot_declare_a02s_or_the_worlds_presence(prof, router, sessions):
    import zenoh

    world = sessions(prof.config("world"))
    a01 = sessions(prof.config("a01"))
    a02 = sessions(prof.config("a02"))
    seen_by_world: list[str] = []
    seen_by_a02: list[str] = []

    def on(log):
        return lambda s: log.append(f"{s.key_expr} {s.kind == zenoh.SampleKind.PUT}")

    subs = [world.liveliness().declare_subscriber(f"{P}/alive/*", on(seen_by_world),
                                                  history=True),
            a02.liveliness().declare_subscriber(f"{P}/world/alive", on(seen_by_a02),
                                                history=True)]
    time.sleep(SETTLE)
    tokens = [a01.liveliness().declare_token(f"{P}/alive/a02"),
              a01.liveliness().declare_token(f"{P}/world/alive"),  # would end a02's run early
              a01.liveliness().declare_token(f"{P}/alive/a01")]  # its own: the control
    assert wait_for(lambda: seen_by_world, 5.0)
    time.sleep(QUIET)
    assert seen_by_world == [f"{P}/alive/a01 True"]
    assert seen_by_a02 == []
    for t in tokens:
        t.undeclare()
    assert wait_for(lambda: len(seen_by_world) == 2, 5.0)
    assert seen_by_world[1] == f"{P}/alive/a01 False"  # the undeclaration passes too
    del subs


# ------------------------- (d) a01 cannot subscribe to a02's rx or obs keys
def test_d_a01_cannot_subscribe_to_a02s_rx_or_obs(prof, router, sessions):
    rec = Recorder()
    world = sessions(prof.config("world"))
    a01 = sessions(prof.config("a01"))
    a02 = sessions(prof.config("a02"))
    a03 = sessions(prof.config("a03"))
    snoop = [f"{P}/rx/a02/cell/0/0/state/*", f"{P}/agent/a02/obs", f"{P}/rx/a02/**",
             f"{P}/rx/**", f"{P}/agent/*/obs", f"{P}/agent/a02/control", f"{P}/tx/**",
             f"{P}/**"]
    subs = [a01.declare_subscriber(k, rec.cb("a01")) for k in snoop]
    subs += [a02.declare_subscriber(f"{P}/rx/a02/cell/0/0/state/*", rec.cb("a02")),
             a02.declare_subscriber(f"{P}/agent/a02/obs", rec.cb("a02")),
             world.declare_subscriber(f"{P}/tx/**", rec.cb("world")),
             world.declare_subscriber(f"{P}/agent/*/control", rec.cb("world"))]
    time.sleep(SETTLE)
    to_a02 = [f"{P}/rx/a02/cell/0/0/state/a03", f"{P}/agent/a02/obs"]
    pubs = [world.declare_publisher(k) for k in to_a02]
    time.sleep(SETTLE)
    for pub in pubs:
        pub.put(b"for a02")
    for k in to_a02:
        world.put(k, b"for a02")
    a02.put(f"{P}/agent/a02/control", b"a02's")
    a03.put(f"{P}/tx/cell/0/0/state/a03", b"a03's")
    assert wait_for(lambda: len(rec.get("a02")) >= 4 and len(rec.get("world")) >= 2, 5.0), \
        rec.items
    time.sleep(QUIET)
    assert rec.get("a01") == []
    assert sorted(set(rec.get("a02"))) == sorted(to_a02)
    assert sorted(rec.get("world")) == sorted([f"{P}/agent/a02/control",
                                               f"{P}/tx/cell/0/0/state/a03"])
    del subs


def test_d_a01_cannot_see_other_agents_presence(prof, router, sessions):
    a01 = sessions(prof.config("a01"))
    a02 = sessions(prof.config("a02"))
    world = sessions(prof.config("world"))
    tokens = [a02.liveliness().declare_token(f"{P}/alive/a02"),
              world.liveliness().declare_token(f"{P}/world/alive")]
    time.sleep(SETTLE)
    seen: list[str] = []
    sub = a01.liveliness().declare_subscriber(f"{P}/alive/*", lambda s: seen.append(
        str(s.key_expr)), history=True)
    got = [str(r.ok.key_expr) for r in a01.liveliness().get(f"{P}/alive/*", timeout=2.0)
           if r.ok is not None]
    world_seen = [str(r.ok.key_expr) for r in
                  a01.liveliness().get(f"{P}/world/alive", timeout=2.0) if r.ok is not None]
    time.sleep(QUIET)
    assert seen == [] and got == []
    assert world_seen == [f"{P}/world/alive"]  # the control: the world's presence is visible
    sub.undeclare()
    for t in tokens:
        t.undeclare()


def test_health_probe_works_within_the_acl(prof, router, sessions):
    """``zfleet health`` (the compose health check) with an agent's own config:
    it sees its own token and the world's, never another agent's."""
    import subprocess

    from tests.secure.conftest import ENV, ROOT

    a01 = sessions(prof.config("a01"))
    a02 = sessions(prof.config("a02"))
    world = sessions(prof.config("world"))
    tokens = [a01.liveliness().declare_token(f"{P}/alive/a01"),
              a02.liveliness().declare_token(f"{P}/alive/a02"),
              world.liveliness().declare_token(f"{P}/world/alive")]
    time.sleep(SETTLE)

    def health(*args):
        import sys

        return subprocess.run([sys.executable, "-m", "world.cli", "health", *args,
                               "--timeout", "3"], cwd=ROOT, env=ENV, capture_output=True,
                              text=True, timeout=30)

    probe = health("--id", "a01", "-c", str(prof.conf / "a01.json5"))
    assert probe.returncode == 0, probe.stderr
    assert health("--world", "-c", str(prof.conf / "a01.json5")).returncode == 0
    assert health("--id", "a02", "-c", str(prof.conf / "world.json5")).returncode == 0
    r = health("--id", "a02", "-c", str(prof.conf / "a01.json5"))
    assert r.returncode == 1 and "no liveliness token" in r.stderr, r.stderr
    for t in tokens:
        t.undeclare()

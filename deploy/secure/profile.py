"""The secure profile's Zenoh configs for one scenario.

``python -m deploy.secure.profile SCENARIO --certs DIR --out DIR
[--listen tls/0.0.0.0:7447] [--connect tls/localhost:7447] [--certs-at PATH]
[--out-at PATH]`` writes into ``--out``:

- ``router.json5``: a router listening on TLS only, mutual TLS
  (``enable_mtls``), user/password authentication against ``credentials.txt``
  and a default-deny ``access_control`` list built from ``protocol.wire``'s
  key layout (``acl`` below: one subject per agent, one for the world),
- ``world.json5`` and ``<id>.json5`` for each class-A agent: client mode, one
  TLS ``connect`` endpoint, the CA, its own client certificate and key, its
  user and password, no scouting,
- ``credentials.txt``: the router's ``user:password`` dictionary. Passwords are
  random; an existing file's entries are kept, so re-running the command (new
  agents, new endpoints) does not rotate them. Delete the file to rotate.

Every file written here holds a secret or points at one: all are mode 0600.
Paths inside the configs are ``--certs-at`` / ``--out-at`` (default: the
absolute ``--certs`` / ``--out``), so a compose file can mount the folders at
``/certs`` and ``/etc/zenoh`` and generate the configs with those paths.

The configs set only the keys this profile overrides, each commented;
everything else keeps Zenoh's default. ``agent/net.py`` applies none of its own
defaults when ``-c FILE`` is given, so the keys of ``deploy/zenoh/*.json5``
(scouting off, the message-size cap, the 3 s lease, the connect retry) are
repeated here.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from deploy.secure import WORLD_ID

MAX_MESSAGE_SIZE = 65536  # bytes, as agent.net.DEFAULT_OVERRIDES
DEFAULT_LISTEN = "tls/0.0.0.0:7447"
DEFAULT_CONNECT = "tls/localhost:7447"
C = "//"  # a dict key holding a comment: written as // lines, never seen by Zenoh


# --------------------------------------------------------------------------- ACL
def acl(fleet: str, agents: Sequence[str], world: str = WORLD_ID) -> dict[str, Any]:
    """The router's ``access_control`` block for ``fleet`` and its class-A ``agents``.

    Default deny, and only ``allow`` rules, so precedence (explicit deny >
    explicit allow > default) never needs reasoning about. The router checks a
    message on ``ingress`` (a client sends it) and again on ``egress`` (the
    router forwards it to a client); both must allow. A message's key must be
    *included* in a rule's key expression (a subscription to ``rx/**`` is not
    covered by a rule on ``rx/a01/**``), and ``@v1`` is a verbatim chunk, so
    every rule spells it. Subjects match the certificate CN *and* the username
    (AND: a key without the password, or a password with another identity's
    certificate, matches no subject and is denied everything), on TLS links only.
    """
    from protocol import wire

    p = f"{fleet}/@v1"
    if wire.clock_key(fleet) != f"{p}/world/clock":  # the layout this ACL is written for
        raise AssertionError("protocol.wire's key layout changed: review deploy/secure/acl")
    world_alive, alive_all = wire.world_alive_key(fleet), wire.alive_sub_key(fleet)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def rule(rid: str, why: str, flow: str, messages: list[str], keys: Iterable[str]) -> str:
        rules.append({C: why, "id": rid, "permission": "allow", "flows": [flow],
                      "messages": messages, "key_exprs": list(keys)})
        return rid

    def subject(sid: str, name: str) -> str:
        subjects.append({"id": sid, "cert_common_names": [name], "usernames": [name],
                         "link_protocols": ["tls"]})
        return sid

    for a in agents:
        own_tx = f"{p}/tx/cell/*/*/state/{a}"  # wire.tx_key(fleet, <any cell>, a)
        own_rx = f"{p}/rx/{a}/cell/*/*/state/*"  # wire.rx_sub_key(fleet, a, ...) and rx_key
        ids = [
            rule(f"{a}/put", f"{a} publishes its state (any cell) and its control; nothing else",
                 "ingress", ["put"], [own_tx, wire.control_key(fleet, a)]),
            rule(f"{a}/token", f"{a} declares its own presence only", "ingress",
                 ["liveliness_token"], [wire.alive_key(fleet, a)]),
            rule(f"{a}/sub", f"{a} subscribes to what the world sends it, and the clock",
                 "ingress", ["declare_subscriber"],
                 [own_rx, wire.obs_key(fleet, a), wire.clock_key(fleet)]),
            rule(f"{a}/live-sub", f"{a} watches the world's presence", "ingress",
                 ["declare_liveliness_subscriber"], [world_alive]),
            rule(f"{a}/live-get", f"{a} may ask whether the world, or itself, is present "
                 "(zfleet health)", "ingress", ["liveliness_query"],
                 [world_alive, wire.alive_key(fleet, a)]),
            rule(f"{a}/recv", f"the router hands {a} its relayed states, observations, clock",
                 "egress", ["put"], [own_rx, wire.obs_key(fleet, a), wire.clock_key(fleet)]),
            rule(f"{a}/recv-token", "... and the world's token (and its own, for health)",
                 "egress", ["liveliness_token"], [world_alive, wire.alive_key(fleet, a)]),
            rule(f"{a}/recv-decl", "... and the world's subscriptions: a client publisher "
                 "sends nothing until the router declares a matching subscriber to it",
                 "egress", ["declare_subscriber"],
                 [wire.tx_sub_key(fleet), wire.control_sub_key(fleet)]),
        ]
        policies.append({"id": f"agent/{a}", "rules": ids,
                         "subjects": [subject(f"agent/{a}", a)]})

    rx_all, obs_all = f"{p}/rx/*/cell/*/*/state/*", f"{p}/agent/*/obs"
    ids = [
        rule("world/put", "the world relays states, sends observations, the clock, the summary",
             "ingress", ["put"], [rx_all, obs_all, wire.clock_key(fleet), wire.summary_key(fleet)]),
        rule("world/token", "the world declares its own presence only", "ingress",
             ["liveliness_token"], [world_alive]),
        rule("world/sub", "the world hears every state broadcast and every control", "ingress",
             ["declare_subscriber"], [wire.tx_sub_key(fleet), wire.control_sub_key(fleet)]),
        rule("world/live-sub", "the world watches the agents' presence", "ingress",
             ["declare_liveliness_subscriber"], [alive_all]),
        rule("world/live-get", "presence queries (zfleet health --world)", "ingress",
             ["liveliness_query"], [alive_all, world_alive]),
        rule("world/recv", "the router hands the world the agents' states and controls",
             "egress", ["put"], [wire.tx_sub_key(fleet), wire.control_sub_key(fleet)]),
        rule("world/recv-token", "... their tokens (and its own, for health)", "egress",
             ["liveliness_token"], [alive_all, world_alive]),
        rule("world/recv-decl", "... and their subscriptions (publisher matching; lock-step "
             "waits on it)", "egress", ["declare_subscriber"],
             [rx_all, obs_all, wire.clock_key(fleet)]),
    ]
    policies.append({"id": "world", "rules": ids, "subjects": [subject("world", world)]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


# ------------------------------------------------------------------------ configs
_LINK_TX = {C: "3 s lease, 4 keep-alives per lease (as deploy/zenoh/*.json5): a lost "
               "process's liveliness token goes within ~3 s instead of 10 s",
            "lease": 3000, "keep_alive": 4,
            "queue": {"size": {C: "16 batches for REAL_TIME (every zfleet message): with "
                                  "Zenoh's default 2, DROP lost observations in each "
                                  "period's burst (as deploy/zenoh/*.json5)",
                               "real_time": 16}}}
_LINK_RX = {C: "zfleet messages are at most 24 kB: refuse far larger at the link "
               "(the default is 1 GiB)",
            "max_message_size": MAX_MESSAGE_SIZE}
_SCOUTING = {C: "nothing is discovered: every link is configured, and only to the router",
             "multicast": {"enabled": False}, "gossip": {"enabled": False}}
_PROTOCOLS = ["tls"]


def router_config(fleet: str, agents: Sequence[str], certs: str, credentials: str,
                  listen: str = DEFAULT_LISTEN) -> dict[str, Any]:
    """The router's config (paths as the router will see them)."""
    return {
        "mode": "router",
        "listen": {C: "TLS only: there is no plain-TCP way in", "endpoints": [listen]},
        "scouting": _SCOUTING,
        "transport": {
            "link": {
                "protocols": _PROTOCOLS,
                "tls": {
                    C: "mutual TLS: clients must present a certificate signed by this CA; "
                       "its CN is what the ACL's cert_common_names match",
                    "root_ca_certificate": f"{certs}/ca.pem",
                    "listen_certificate": f"{certs}/router.pem",
                    "listen_private_key": f"{certs}/router.key",
                    "enable_mtls": True,
                },
                "tx": _LINK_TX,
                "rx": _LINK_RX,
            },
            "auth": {"usrpwd": {
                C: "every session must also present a user:password from this file "
                   "(an HMAC challenge: TLS is what keeps it secret on the wire)",
                "dictionary_file": credentials}},
        },
        "access_control": acl(fleet, agents),
    }


def client_config(name: str, password: str, certs: str,
                  connect: str = DEFAULT_CONNECT) -> dict[str, Any]:
    """A world or agent client config; ``name`` is its CN and username."""
    files = "world" if name == WORLD_ID else name
    return {
        "mode": "client",
        "connect": {
            C: "the router only; its host must be a SAN of router.pem "
               "(python -m deploy.secure.certs --router-host)",
            "endpoints": [connect],
            "timeout_ms": 30000, "exit_on_failure": False,
            "retry": {"period_init_ms": 500, "period_max_ms": 4000,
                      "period_increase_factor": 2},
        },
        "scouting": _SCOUTING,
        "transport": {
            "link": {
                "protocols": _PROTOCOLS,
                "tls": {
                    C: f"check the router against the CA and the endpoint's host name; "
                       f"present {files}.pem (CN {name})",
                    "root_ca_certificate": f"{certs}/ca.pem",
                    "verify_name_on_connect": True,
                    "enable_mtls": True,
                    "connect_certificate": f"{certs}/{files}.pem",
                    "connect_private_key": f"{certs}/{files}.key",
                },
                "tx": _LINK_TX,
                "rx": _LINK_RX,
            },
            "auth": {"usrpwd": {C: "this identity's password: keep this file 0600",
                                "user": name, "password": password}},
        },
    }


# ------------------------------------------------------------------------- JSON5
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def to_json5(value: Any, header: Sequence[str] = (), indent: int = 0) -> str:
    """JSON5 text: unquoted keys, short lists on one line, ``"//"`` keys as comments."""
    pad, inner = "  " * indent, "  " * (indent + 1)
    if isinstance(value, dict):
        lines = ["{"]
        for k, v in value.items():
            if k == C:
                lines += [f"{inner}// {c}" for c in _wrap(v, 96 - len(inner))]
                continue
            key = k if _IDENT.fullmatch(k) else json.dumps(k)
            lines.append(f"{inner}{key}: {to_json5(v, indent=indent + 1)},")
        text = "\n".join([*lines, f"{pad}}}"])
    elif isinstance(value, list) and all(not isinstance(v, dict | list) for v in value):
        one = "[" + ", ".join(json.dumps(v) for v in value) + "]"
        if len(one) + len(inner) <= 96:
            text = one
        else:
            text = "[\n" + "".join(f"{inner}{json.dumps(v)},\n" for v in value) + f"{pad}]"
    elif isinstance(value, list):
        text = "[\n" + "".join(f"{inner}{to_json5(v, indent=indent + 1)},\n"
                               for v in value) + f"{pad}]"
    else:
        text = json.dumps(value)
    if indent == 0:
        return "".join(f"// {h}\n" for h in header) + text + "\n"
    return text


def _wrap(text: str, width: int) -> list[str]:
    out, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            out.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return [*out, line] if line else out


def strip_comments(value: Any) -> Any:
    """``value`` without the ``"//"`` comment keys (what Zenoh sees)."""
    if isinstance(value, dict):
        return {k: strip_comments(v) for k, v in value.items() if k != C}
    if isinstance(value, list):
        return [strip_comments(v) for v in value]
    return value


# -------------------------------------------------------------------------- files
def _write_secret(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    path.chmod(0o600)


def load_credentials(path: Path) -> dict[str, str]:
    """``user:password`` lines (the router's dictionary format)."""
    out: dict[str, str] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            user, sep, pw = line.partition(":")
            if sep and user:
                out[user] = pw
    return out


def generate(scenario: Any, certs: Path, out: Path, *, listen: str = DEFAULT_LISTEN,
             connect: str = DEFAULT_CONNECT, certs_at: str | None = None,
             out_at: str | None = None) -> dict[str, Path]:
    """Write every config of ``scenario``'s secure profile (a
    ``protocol.scenario.Scenario``); returns {name: path}: ``credentials``,
    ``router``, ``world`` and each agent id."""
    fleet = scenario.net.fleet
    agents = [a.id for a in scenario.class_a]
    for ep in (listen, connect):
        if not ep.startswith("tls/"):
            raise ValueError(f"{ep!r}: the secure profile is TLS only (tls/HOST:PORT)")
    missing = [n for n in ("ca", "router", "world", *agents)
               if not (certs / f"{n}.pem").exists()
               or (n != "ca" and not (certs / f"{n}.key").exists())]
    if missing:
        raise FileNotFoundError(
            f"no certificate/key in {certs} for {', '.join(missing)}: run python -m "
            f"deploy.secure.certs --out {certs} --agents {','.join(agents)}")
    certs_path = certs_at or str(certs.resolve())
    out_path = out_at or str(out.resolve())
    creds_file = out / "credentials.txt"
    creds = load_credentials(creds_file)
    for name in (WORLD_ID, *agents):
        creds.setdefault(name, secrets.token_urlsafe(24))
    _write_secret(creds_file, "".join(f"{u}:{pw}\n" for u, pw in creds.items()))
    written = {"credentials": creds_file, "router": out / "router.json5"}
    _write_secret(written["router"], to_json5(
        router_config(fleet, agents, certs_path, f"{out_path}/credentials.txt", listen),
        [f"zfleet secure profile: the router of fleet {fleet!r} ({scenario.name}).",
         "Generated by python -m deploy.secure.profile: regenerate, do not edit.",
         "The only node that listens; the world and every agent are its clients, so every",
         "message crosses the access-control list below (docs/secure.md)."]))
    for name in (WORLD_ID, *agents):
        fname = "world" if name == WORLD_ID else name
        written[fname] = out / f"{fname}.json5"
        _write_secret(written[fname], to_json5(
            client_config(name, creds[name], certs_path, connect),
            [f"zfleet secure profile: {fname} of fleet {fleet!r} ({scenario.name}), a client",
             "of the router. Generated by python -m deploy.secure.profile. Holds a password."]))
    return written


def check(paths: Iterable[Path]) -> None:
    """Load every config in Zenoh (an unknown key or a bad value is an error there)."""
    import zenoh

    for p in paths:
        if p.suffix == ".json5":
            zenoh.Config.from_file(str(p))


def main(argv: list[str] | None = None) -> int:
    from protocol.scenario import ScenarioError, load_scenario

    p = argparse.ArgumentParser(prog="python -m deploy.secure.profile",
                                description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario file or bundled name (default: the bundled default)")
    p.add_argument("--certs", type=Path, required=True,
                   help="the folder python -m deploy.secure.certs wrote")
    p.add_argument("--out", type=Path, required=True, help="output folder for the configs")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario override (net.fleet matters here); repeatable")
    p.add_argument("--listen", default=DEFAULT_LISTEN,
                   help=f"the router's endpoint (default {DEFAULT_LISTEN})")
    p.add_argument("--connect", default=DEFAULT_CONNECT,
                   help=f"the endpoint clients dial (default {DEFAULT_CONNECT})")
    p.add_argument("--certs-at", default=None,
                   help="where --certs is at run time, e.g. /certs in a container")
    p.add_argument("--out-at", default=None,
                   help="where --out is at run time (the router reads credentials.txt there)")
    args = p.parse_args(argv)
    try:
        sc = load_scenario(args.scenario, args.overrides)
        written = generate(sc, args.certs, args.out, listen=args.listen, connect=args.connect,
                           certs_at=args.certs_at, out_at=args.out_at)
        check(written.values())
    except ScenarioError as e:
        for path, msg in e.problems:
            print(f"error: {path}: {msg}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # zenoh.ZError from check(): a config Zenoh refuses
        print(f"error: a generated config does not load in Zenoh: {e}", file=sys.stderr)
        return 1
    print(f"secure profile for {sc.name!r} (fleet {sc.net.fleet!r}, {len(sc.class_a)} "
          f"agents) in {args.out}: {', '.join(sorted(p.name for p in written.values()))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

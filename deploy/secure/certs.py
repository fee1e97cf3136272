"""A throw-away CA and the certificates of a secure fleet, with the openssl CLI.

``python -m deploy.secure.certs --out DIR [--agents a01,a02] [--scenario NAME]
[--router-host HOST ...]`` writes into DIR:

- ``ca.pem`` / ``ca.key``: the CA (P-256, self-signed). Every host needs
  ``ca.pem``; ``ca.key`` only issues certificates: keep it off the fleet's hosts,
- ``router.pem`` / ``router.key``: the router's server certificate, SANs
  ``localhost``, ``127.0.0.1`` and every ``--router-host`` (the names clients
  dial: ``verify_name_on_connect`` checks them),
- ``world.pem`` / ``world.key`` (CN ``world.zfleet``) and ``<id>.pem`` /
  ``<id>.key`` for every agent (CN = the agent id): client certificates for
  mutual TLS; the router's ACL matches these CNs.

Agents are ``--agents`` if given, else the class-A agents of ``--scenario``
(default: the bundled default scenario). Keys are mode 0600, certificates are
valid for 30 days. Running it again keeps the CA and every certificate that is
still good, and issues only what is missing (new agents, new router names,
expiring certificates); ``--force`` makes a new CA and re-issues everything
(which invalidates every certificate the old CA signed). Nothing here is a
Python dependency: only the ``openssl`` command.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

from deploy.secure import ROUTER_ID, WORLD_ID

DAYS = 30  # throw-away: a month is plenty for tests and trials
DEFAULT_ROUTER_HOSTS = ("localhost", "127.0.0.1")


class CertError(RuntimeError):
    """openssl is missing or failed."""


def _openssl() -> str:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("the openssl command-line tool is required to generate certificates "
                        "(apt-get install openssl: OpenSSL 3 on PATH); "
                        "it was not found on PATH")
    return exe


def _run(args: Sequence[str]) -> None:
    _out(args)


def _out(args: Sequence[str]) -> str:
    r = subprocess.run([_openssl(), *args], capture_output=True, text=True, timeout=60)
    if r.returncode != 0:
        raise CertError(f"openssl {args[0]} failed ({r.returncode}): {r.stderr.strip()}")
    return r.stdout


def _key(path: Path) -> None:
    """A P-256 private key, PKCS#8 PEM (what rustls reads), mode 0600."""
    _run(["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256",
          "-out", str(path)])
    path.chmod(0o600)


def _san(hosts: Iterable[str]) -> str:
    out = []
    for h in hosts:
        try:
            ipaddress.ip_address(h)
            out.append(f"IP:{h}")
        except ValueError:
            out.append(f"DNS:{h}")
    return ",".join(out)


def make_ca(out: Path, name: str = "ca", cn: str = "zfleet throw-away CA") -> tuple[Path, Path]:
    """A self-signed CA: ``<name>.pem``, ``<name>.key``."""
    key, crt = out / f"{name}.key", out / f"{name}.pem"
    _key(key)
    _run(["req", "-x509", "-new", "-key", str(key), "-sha256", "-days", str(DAYS),
          "-subj", f"/O=zfleet/CN={cn}", "-out", str(crt),
          "-addext", "basicConstraints=critical,CA:TRUE,pathlen:0",
          "-addext", "keyUsage=critical,keyCertSign,cRLSign",
          "-addext", "subjectKeyIdentifier=hash"])
    return crt, key


def issue(out: Path, name: str, cn: str, ca: tuple[Path, Path], *, server_hosts:
          Sequence[str] = ()) -> tuple[Path, Path]:
    """A leaf certificate signed by ``ca``: a server certificate with SANs
    ``server_hosts`` if given, else a client certificate. ``<name>.pem``/``.key``."""
    ca_crt, ca_key = ca
    key, crt = out / f"{name}.key", out / f"{name}.pem"
    _key(key)
    ext = ["basicConstraints=critical,CA:FALSE", "keyUsage=critical,digitalSignature",
           "subjectKeyIdentifier=hash", "authorityKeyIdentifier=keyid"]
    if server_hosts:
        ext += ["extendedKeyUsage=serverAuth", f"subjectAltName={_san(server_hosts)}"]
    else:
        ext += ["extendedKeyUsage=clientAuth"]
    with tempfile.TemporaryDirectory() as tmp:
        csr, extfile = Path(tmp) / "req.csr", Path(tmp) / "ext.cnf"
        extfile.write_text("\n".join(ext) + "\n")
        _run(["req", "-new", "-key", str(key), "-subj", f"/O=zfleet/CN={cn}", "-out", str(csr)])
        _run(["x509", "-req", "-in", str(csr), "-CA", str(ca_crt), "-CAkey", str(ca_key),
              "-set_serial", str(int.from_bytes(os.urandom(12), "big")), "-sha256",
              "-days", str(DAYS), "-extfile", str(extfile), "-out", str(crt)])
    return crt, key


def agent_ids(agents: str | None, scenario: str | None) -> list[str]:
    """``--agents`` (comma-separated) or the class-A ids of ``scenario``."""
    if agents:
        ids = [a.strip() for a in agents.split(",") if a.strip()]
    else:
        from protocol.scenario import load_scenario

        ids = [a.id for a in load_scenario(scenario).class_a]
    from protocol.scenario import ID_PATTERN

    bad = [a for a in ids if not ID_PATTERN.fullmatch(a)]
    if bad:
        raise ValueError(f"bad agent id(s) {bad}: ids match {ID_PATTERN.pattern}")
    if len(set(ids)) != len(ids):
        raise ValueError("duplicate agent ids")
    return ids


def _still_good(crt: Path, key: Path, ca_crt: Path, hosts: Sequence[str] = ()) -> bool:
    """``crt`` exists with its key, chains to ``ca_crt``, is valid for another day
    and (for the router) names exactly ``hosts``."""
    if not (crt.exists() and key.exists()):
        return False
    try:
        _run(["verify", "-CAfile", str(ca_crt), str(crt)])
        _run(["x509", "-in", str(crt), "-noout", "-checkend", "86400"])
        if _out(["x509", "-in", str(crt), "-noout", "-pubkey"]) != \
                _out(["pkey", "-in", str(key), "-pubout"]):
            return False  # the key is not this certificate's
    except CertError:
        return False
    if hosts:
        sans = _out(["x509", "-in", str(crt), "-noout", "-ext", "subjectAltName"])
        have = {h.strip().replace("IP Address:", "IP:") for h in
                sans.split("\n", 1)[-1].split(",") if h.strip()}
        return have == set(_san(hosts).split(","))
    return True


def generate(out: Path, ids: Sequence[str], *, router_hosts: Sequence[str] =
             DEFAULT_ROUTER_HOSTS, force: bool = False) -> dict[str, str]:
    """The CA, the router's server certificate, the world's and every agent's
    client certificate, in ``out``. An existing CA is kept (``force``: a new one,
    and everything re-issued); so is every certificate it signed that is still
    valid, so running this again only adds what is missing (new agents, new
    router host names). Returns {name: "issued" | "kept"}."""
    _openssl()
    out.mkdir(parents=True, exist_ok=True)
    ca = out / "ca.pem", out / "ca.key"
    status: dict[str, str] = {}
    if force or not (ca[0].exists() and ca[1].exists()):
        make_ca(out)
        status["ca"] = "issued"
    else:
        status["ca"] = "kept"
    wanted = [("router", ROUTER_ID, list(router_hosts)), ("world", WORLD_ID, []),
              *((a, a, []) for a in ids)]
    for name, cn, hosts in wanted:
        crt, key = out / f"{name}.pem", out / f"{name}.key"
        if status["ca"] == "kept" and _still_good(crt, key, ca[0], hosts):
            status[name] = "kept"
        else:
            issue(out, name, cn, ca, server_hosts=hosts)
            status[name] = "issued"
    return status


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.secure.certs",
                                description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="output folder (keys are 0600)")
    p.add_argument("--agents", default=None, help="comma-separated agent ids, e.g. a01,a02")
    p.add_argument("--scenario", default=None,
                   help="take the class-A ids of this scenario (default: the bundled default)")
    p.add_argument("--router-host", action="append", default=[], metavar="HOST",
                   help="extra DNS name or IP for the router certificate (repeatable), "
                        "e.g. the compose service name 'router'")
    p.add_argument("--force", action="store_true",
                   help="a new CA, and every certificate re-issued")
    args = p.parse_args(argv)
    try:
        ids = agent_ids(args.agents, args.scenario)
        hosts = list(dict.fromkeys([*DEFAULT_ROUTER_HOSTS, *args.router_host]))
        status = generate(args.out, ids, router_hosts=hosts, force=args.force)
    except CertError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # bad ids, ScenarioError
        print(f"error: {e}", file=sys.stderr)
        return 2
    issued = [n for n, v in status.items() if v == "issued"]
    print(f"{args.out}: CA {status['ca']}; router ({', '.join(hosts)}), world and "
          f"{len(ids)} agents: {len(issued) - (status['ca'] == 'issued')} issued, "
          f"{sum(v == 'kept' for n, v in status.items() if n != 'ca')} kept")
    return 0


if __name__ == "__main__":
    sys.exit(main())

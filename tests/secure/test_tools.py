"""The two generators as users run them: ``python -m deploy.secure.certs`` and
``python -m deploy.secure.profile`` (no router needed)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.secure.conftest import ENV, ROOT

pytestmark = pytest.mark.secure


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=120)


def _fingerprint(path) -> str:
    return subprocess.run(["openssl", "x509", "-in", str(path), "-noout", "-fingerprint"],
                          capture_output=True, text=True, check=True).stdout


def test_certs_are_issued_once_and_extended_on_demand(tmp_path):
    d = tmp_path / "certs"
    r = _run("deploy.secure.certs", "--out", str(d), "--agents", "a01,a02")
    assert r.returncode == 0, r.stderr
    names = {p.name for p in d.iterdir()}
    assert names == {f"{n}.{e}" for n in ("ca", "router", "world", "a01", "a02")
                     for e in ("pem", "key")}
    subj = subprocess.run(["openssl", "x509", "-in", str(d / "a01.pem"), "-noout", "-subject"],
                          capture_output=True, text=True, check=True).stdout
    assert "CN = a01" in subj or "CN=a01" in subj
    sans = subprocess.run(["openssl", "x509", "-in", str(d / "router.pem"), "-noout", "-ext",
                           "subjectAltName"], capture_output=True, text=True, check=True).stdout
    assert "DNS:localhost" in sans and "IP Address:127.0.0.1" in sans
    before = {n: _fingerprint(d / f"{n}.pem") for n in ("ca", "a01", "router")}
    # Again, with one more agent and a compose host name: the CA and a01 are kept.
    r = _run("deploy.secure.certs", "--out", str(d), "--agents", "a01,a02,a03",
             "--router-host", "router")
    assert r.returncode == 0, r.stderr
    assert "2 issued" in r.stdout, r.stdout  # a03 and the router (new SAN)
    assert _fingerprint(d / "ca.pem") == before["ca"]
    assert _fingerprint(d / "a01.pem") == before["a01"]
    assert _fingerprint(d / "router.pem") != before["router"]
    r = _run("deploy.secure.certs", "--out", str(d), "--agents", "a01", "--force")
    assert r.returncode == 0 and _fingerprint(d / "ca.pem") != before["ca"]


def test_certs_say_what_is_wrong(tmp_path, monkeypatch):
    from deploy.secure import certs

    r = _run("deploy.secure.certs", "--out", str(tmp_path), "--agents", "A01")
    assert r.returncode == 2 and "bad agent id" in r.stderr
    monkeypatch.setattr(certs.shutil, "which", lambda _name: None)
    with pytest.raises(certs.CertError, match="openssl command-line tool is required"):
        certs.generate(tmp_path / "x", ["a01"])


def test_profile_cli_writes_loadable_private_configs(tmp_path):
    c = tmp_path / "certs"
    assert _run("deploy.secure.certs", "--out", str(c), "--scenario", "circle").returncode == 0
    out = tmp_path / "conf"
    r = _run("deploy.secure.profile", "circle", "--certs", str(c), "--out", str(out))
    assert r.returncode == 0, r.stderr
    from deploy.secure.profile import load_credentials
    from protocol.scenario import load_scenario

    ids = [a.id for a in load_scenario("circle").class_a]
    assert {p.name for p in out.iterdir()} == {"router.json5", "world.json5", "credentials.txt",
                                               *(f"{a}.json5" for a in ids)}
    creds = load_credentials(out / "credentials.txt")
    # Re-running keeps the passwords (so a deployed fleet is not locked out) ...
    r = _run("deploy.secure.profile", "circle", "--certs", str(c), "--out", str(out),
             "--connect", "tls/router:7447", "--certs-at", "/certs", "--out-at", "/etc/zenoh")
    assert r.returncode == 0, r.stderr
    assert load_credentials(out / "credentials.txt") == creds
    text = (out / "a01.json5").read_text()
    assert '"/certs/a01.pem"' in text and '"tls/router:7447"' in text
    assert creds["a01"] in text and creds["a02"] not in text
    assert '"/etc/zenoh/credentials.txt"' in (out / "router.json5").read_text()
    # ... and the profile is TLS only, and needs every certificate.
    r = _run("deploy.secure.profile", "circle", "--certs", str(c), "--out", str(out),
             "--listen", "tcp/0.0.0.0:7447")
    assert r.returncode == 2 and "TLS only" in r.stderr
    r = _run("deploy.secure.profile", "paper-20", "--certs", str(c), "--out", str(out))
    assert r.returncode == 2 and "no certificate/key" in r.stderr

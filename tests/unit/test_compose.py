"""``zfleet compose`` and the deploy/ files: the shape of the compose projects.

PyYAML is not a dependency, so the compose files are read back with the small
block-YAML reader below: exactly the subset ``world.compose.dump_yaml`` writes
and deploy/docker-compose.yml uses (block mappings, lists of scalars in flow or
block style, double-quoted or plain scalars, anchors, aliases, ``<<`` merges,
comments). Anything outside that subset is an error here, not a guess.
"""

from __future__ import annotations

import copy
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from protocol.scenario import Scenario, bundled_scenarios, load_scenario
from world import compose
from world.cli import main

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"


# ------------------------------------------------------------ a small YAML reader
def _strip_comment(line: str) -> str:
    in_str = esc = False
    for i, ch in enumerate(line):
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch == "#" and (i == 0 or line[i - 1] == " "):
            return line[:i].rstrip()
    return line.rstrip()


def _depth(s: str) -> int:
    """Open flow brackets left after ``s`` (outside strings)."""
    d, in_str, esc = 0, False, False
    for ch in s:
        if in_str:
            esc = not esc and ch == "\\"
            if ch == '"' and not esc:
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            d += 1
        elif ch in "]}":
            d -= 1
    assert not in_str, f"unterminated string in {s!r}"
    return d


def _split_flow(inner: str) -> list[str]:
    parts, cur, in_str, esc = [], "", False, False
    for ch in inner:
        if in_str:
            cur += ch
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
            cur += ch
        elif ch == ",":
            parts.append(cur.strip())
            cur = ""
        else:
            assert ch not in "[]{}", f"nested flow collections are not in the subset: {inner!r}"
            cur += ch
    if cur.strip():
        parts.append(cur.strip())
    return parts


_INT = re.compile(r"[-+]?[0-9]+")
_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")


def _scalar(s: str) -> Any:
    if s.startswith('"'):
        return json.loads(s)
    assert s and s[0] not in "'&*!|>%@`{[-?:,", f"not a scalar of the subset: {s!r}"
    if s in ("true", "false"):
        return s == "true"
    if s in ("null", "~"):
        return None
    if _INT.fullmatch(s):
        return int(s)
    if _FLOAT.fullmatch(s):
        return float(s)
    return s


def load_yaml(text: str) -> Any:
    lines: list[str] = []
    pending = ""
    for raw in text.splitlines():
        assert "\t" not in raw, "tabs"
        line = _strip_comment(raw)
        if not line.strip():
            continue
        pending = f"{pending} {line.strip()}" if pending else line
        if _depth(pending) == 0:
            lines.append(pending)
            pending = ""
    assert not pending, f"unclosed flow collection: {pending!r}"
    anchors: dict[str, Any] = {}

    def indent(i: int) -> int:
        return len(lines[i]) - len(lines[i].lstrip(" "))

    def inline(s: str) -> Any:
        s = s.strip()
        if s.startswith("*"):
            return copy.deepcopy(anchors[s[1:]])
        if s == "{}":
            return {}
        if s.startswith("["):
            assert s.endswith("]"), s
            return [_scalar(p) for p in _split_flow(s[1:-1])]
        return _scalar(s)

    def block(i: int, ind: int) -> tuple[Any, int]:
        if lines[i].lstrip().startswith("- "):
            items = []
            while i < len(lines) and indent(i) == ind and lines[i].lstrip().startswith("- "):
                items.append(inline(lines[i].lstrip()[2:]))
                i += 1
            return items, i
        out: dict[str, Any] = {}
        merges: list[dict[str, Any]] = []
        while i < len(lines) and indent(i) == ind:
            content = lines[i].strip()
            m = re.match(r'("(?:[^"\\]|\\.)*"|[^\s"][^:]*?|<<):(?: (.*))?$', content)
            assert m, f"not a mapping entry: {content!r}"
            key = json.loads(m.group(1)) if m.group(1).startswith('"') else m.group(1)
            rest = (m.group(2) or "").strip()
            i += 1
            if rest == "" or rest.startswith("&"):
                if i < len(lines) and indent(i) > ind:
                    value, i = block(i, indent(i))
                else:
                    value = None
                if rest:
                    anchors[rest[1:]] = copy.deepcopy(value)
            else:
                value = inline(rest)
            if key == "<<":
                assert isinstance(value, dict), "<< needs a mapping"
                merges.append(value)
            else:
                assert key not in out, f"duplicate key {key!r}"
                out[key] = value
        assert i >= len(lines) or indent(i) < ind, f"bad indentation at {lines[i]!r}"
        for m in merges:  # explicit keys win over merged ones, as in YAML
            for k, v in m.items():
                out.setdefault(k, v)
        return out, i

    doc, end = block(0, 0)
    assert end == len(lines)
    return doc


def test_reader_on_a_known_document():
    text = ('# c\nx-a: &a\n  k: 1   # trailing\n  l: ["p", "q #not a comment",\n'
            '      "r"]\nm:\n  <<: *a\n  k: 2\n  n:\n    - "x"\n    - y\n  e: {}\n')
    assert load_yaml(text) == {"x-a": {"k": 1, "l": ["p", "q #not a comment", "r"]},
                               "m": {"k": 2, "l": ["p", "q #not a comment", "r"],
                                     "n": ["x", "y"], "e": {}}}


@pytest.mark.parametrize("value", [
    "yes", "no", "on", "off", "true", "null", "~", "123", "1e5", "0x1f", "1:30", ".5",
    ".inf", ".NaN", "../x", "./x", "a,b", "=", "<<", "%x", "@x", "?x", "|x", ">x",
    "a: b", "#x", "x #y", "-c", "*x", "&x", "!x", "${X}", "[a]", "{a}", "'q'", '"q"',
    "ϱ", "", " lead", "trail ", "a\\b", "line\nbreak", "zfleet:latest", "on-failure:3",
    "tcp/[::]:7447", "10s", "x:", "http://127.0.0.1:8000/@/*/router",
])
def test_emitter_round_trips_any_string(value):
    doc = {"m": {"v": value, "l": [value, "-e", value]}}
    text = compose.dump_yaml(doc)
    assert load_yaml(text) == doc
    for line in text.splitlines():  # YAML 1.1 booleans and numbers are never left bare
        _, _, v = line.partition("v: ")
        assert v.lower() not in {"yes", "no", "on", "off", "true", "null", "~", "123", "1e5"}


def test_emitter_wraps_long_lists_without_splitting_option_and_value():
    cmd = ["agent", "/scenarios/s.toml"] + [x for k in range(12) for x in ("--set", f"k{k}=v")]
    text = compose.dump_yaml({"s": {"command": cmd}})
    assert all(len(line) <= 100 for line in text.splitlines())
    assert all(not line.rstrip().endswith('"--set",') for line in text.splitlines())
    assert load_yaml(text)["s"]["command"] == cmd


# ------------------------------------------------------------------ scenarios
def _toml_scenario(path: Path, n_a: int = 12, n_b: int = 4, name: str = "mixed-12a4b") -> Path:
    rows = [f'name = "{name}"', "[sim]", "duration = 30.0"]
    for k in range(n_a):
        x = -11.0 + 2.0 * k
        rows += ["[[agents]]", f'id = "a{k + 1:02d}"', 'class = "A"',
                 f"start = [{x}, 0.0, 1.57]", f"goal = [{-x}, 8.0]"]
    for k in range(n_b):
        rows += ["[[agents]]", f'id = "b{k + 1:02d}"', 'class = "B"',
                 f"start = [{-6.0 + 4.0 * k}, -6.0, 0.0]", "speed = 0.2"]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture
def mixed(tmp_path: Path) -> Path:
    return _toml_scenario(tmp_path / "mixed.toml")


# ------------------------------------------------------------------ shape rules
def _host_path(compose_file: Path, service: dict[str, Any], target: str) -> Path:
    """The host file a service mounts at ``target`` (read-only)."""
    for v in service.get("volumes", []):
        src, _, rest = v.partition(":")
        dst, _, mode = rest.partition(":")
        if dst == target:
            assert mode == "ro", f"{target} must be mounted read-only"
            return (compose_file.parent / src).resolve()
    raise AssertionError(f"nothing mounted at {target}")


def _config_of(compose_file: Path, service: dict[str, Any]):
    """The Zenoh config a zfleet service or the router runs with (``-c FILE``)."""
    import zenoh

    cmd = service["command"]
    target = cmd[cmd.index("-c") + 1]
    path = _host_path(compose_file, service, target)
    return zenoh.Config.from_file(str(path))


def _get(conf, key: str) -> Any:
    return json.loads(conf.get_json(key))


def _scenario_of(compose_file: Path, service: dict[str, Any]) -> Scenario:
    cmd = service["command"]
    in_ctr = cmd[1] if len(cmd) > 1 and cmd[1].startswith("/scenarios/") else None
    in_ctr = in_ctr or service["environment"]["ZFLEET_SCENARIO"]
    assert in_ctr.startswith("/scenarios/")
    return load_scenario(_host_path(compose_file, service, in_ctr))


def check_shape(compose_file: Path, expect: Scenario) -> dict[str, Any]:
    """Every rule a zfleet compose project must follow; returns the parsed file."""
    text = compose_file.read_text()
    doc = load_yaml(text)
    services = doc["services"]
    assert "--multicast-scouting" not in text and "224.0.0.224" not in text
    for name, s in services.items():
        assert s.get("network_mode") != "host", name
        assert s.get("restart") not in (None, "no"), f"{name}: no restart policy"
        hc = s.get("healthcheck")
        assert hc and hc["test"] and hc["test"][0] in ("CMD", "CMD-SHELL"), f"{name}: healthcheck"
        assert not hc.get("disable"), name
        assert s.get("init") is True, f"{name}: init"
        # thin-stream TCP in every container, the router's too (docs/deploy.md)
        assert s.get("sysctls") == {"net.ipv4.tcp_thin_linear_timeouts": 1}, name

    routers = {n: s for n, s in services.items() if s["image"].startswith("eclipse/zenoh:")}
    assert list(routers) == ["router"], routers
    router = routers["router"]
    assert re.fullmatch(r"eclipse/zenoh:1\.10\.\d+", router["image"]), "pin the 1.10 line"
    rconf = _config_of(compose_file, router)
    assert _get(rconf, "mode") == "router"
    assert _get(rconf, "scouting/multicast/enabled") is False
    assert any(e.endswith(":7447") for e in _get(rconf, "listen/endpoints"))
    assert "7447" in " ".join(router.get("ports", []))

    worlds = {n: s for n, s in services.items() if s.get("command", [None])[0] == "world"}
    agents = {n: s for n, s in services.items() if s.get("command", [None])[0] == "agent"}
    assert list(worlds) == ["world"]
    assert set(services) == {"router", "world", *agents}
    ids = [a.id for a in expect.class_a]
    assert sorted(s["environment"]["AGENT_ID"] for s in agents.values()) == sorted(ids)
    assert sorted(agents) == sorted(f"agent-{i}" for i in ids)
    assert not any(b.id in name for b in expect.class_b for name in services)

    for name, s in {**worlds, **agents}.items():
        assert s["image"], name
        deps = s["depends_on"]
        assert deps["router"]["condition"] == "service_healthy", name
        conf = _config_of(compose_file, s)
        assert _get(conf, "mode") == "client", name
        assert _get(conf, "scouting/multicast/enabled") is False, name
        assert _get(conf, "transport/link/rx/max_message_size") == 65536
        assert _get(conf, "transport/link/tx/queue/size/real_time") == 16, name
        assert _get(conf, "connect/endpoints") == ["tcp/router:7447"], name
        if "-e" in s["command"]:  # a command-line endpoint replaces the file's
            assert s["command"][s["command"].index("-e") + 1] == "tcp/router:7447"
        sc = _scenario_of(compose_file, s)
        assert [a.id for a in sc.class_a] == ids, name
        assert s["environment"]["ZFLEET_FLEET"] == expect.net.fleet
    for name, s in agents.items():
        assert s["environment"]["AGENT_ID"] == name.removeprefix("agent-")
        assert "zfleet" in s["healthcheck"]["test"] and "health" in s["healthcheck"]["test"]
        assert "--id" not in s["command"], "the id comes from AGENT_ID"
    assert "--world" in worlds["world"]["healthcheck"]["test"]
    return doc


# ---------------------------------------------------------------- generated
def test_generated_project_12_class_a_4_class_b(mixed, tmp_path, capsys):
    out = tmp_path / "proj"
    assert main(["compose", str(mixed), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    sc = load_scenario(mixed)
    assert len(sc.class_a) == 12 and len(sc.class_b) == 4
    doc = check_shape(out / "docker-compose.yml", sc)
    assert len([n for n in doc["services"] if n.startswith("agent-")]) == 12
    assert doc["name"] == "zfleet-mixed-12a4b"
    assert (out / "scenarios" / "mixed.toml").read_bytes() == mixed.read_bytes()
    for p in ("docker-compose.yml", "zenoh/router.json5", "zenoh/world.json5",
              "zenoh/agent.json5", "scenarios/mixed.toml"):
        assert str(out / p) in printed


@pytest.mark.parametrize("name", bundled_scenarios())
def test_generated_project_for_bundled_scenarios(name, tmp_path):
    out = tmp_path / name
    assert main(["compose", name, "--out", str(out)]) == 0
    sc = load_scenario(name)
    check_shape(out / "docker-compose.yml", sc)
    bundled = ROOT / "protocol" / "scenarios" / f"{name}.toml"
    assert (out / "scenarios" / f"{name}.toml").read_bytes() == bundled.read_bytes()


def test_options_reach_every_process(mixed, tmp_path):
    out = tmp_path / "p"
    rc = main(["compose", str(mixed), "--out", str(out), "--set", "sim.duration=12",
               "--set", 'name="cost$1"', "--image", "reg.example/zfleet:0.1",
               "--router-image", "eclipse/zenoh:1.10.9", "--speed", "4", "--lockstep"])
    assert rc == 0
    doc = load_yaml((out / "docker-compose.yml").read_text())
    s = doc["services"]
    assert s["router"]["image"] == "eclipse/zenoh:1.10.9"
    for name, svc in s.items():
        if name == "router":
            continue
        cmd = svc["command"]
        assert svc["image"] == "reg.example/zfleet:0.1"
        assert "pull_policy" not in svc  # only the local default image is never pulled
        assert cmd[cmd.index("--speed") + 1] == "4.0"
        sets = [cmd[i + 1] for i, x in enumerate(cmd) if x == "--set"]
        assert sets == ["sim.duration=12", 'name="cost$$1"']  # $$: compose's literal $
    assert "--lockstep" in s["world"]["command"]
    assert "--lockstep" not in s["agent-a01"]["command"]
    assert s["world"]["command"][s["world"]["command"].index("--out") + 1] == "/runs/cost-1"


def test_default_image_is_local_only(tmp_path):
    assert main(["compose", "circle", "--out", str(tmp_path)]) == 0
    doc = load_yaml((tmp_path / "docker-compose.yml").read_text())
    for name, svc in doc["services"].items():
        if name != "router":
            assert svc["image"] == "zfleet:latest" and svc["pull_policy"] == "never"


def test_broken_scenario_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[agents]]\nid = "a01"\nclass = "A"\nstart = [0, 0]\n')
    out = tmp_path / "out"
    assert main(["compose", str(bad), "--out", str(out)]) == 2
    assert "agents[0]" in capsys.readouterr().err
    assert not out.exists()
    assert main(["compose", "no-such-scenario", "--out", str(out)]) == 2
    assert main(["compose", str(bad).replace("bad", "missing"), "--out", str(out)]) == 2
    assert main(["compose", "circle", "--out", str(out), "--set", "sim.dt=-1"]) == 2
    with pytest.raises(SystemExit) as e:  # refused by the flag's own type, as argparse does
        main(["compose", "circle", "--out", str(out), "--speed", "0"])
    assert e.value.code == 2
    assert not out.exists()


# ------------------------------------------------------------------ deploy/
@pytest.mark.parametrize("name", ["router.json5", "world.json5", "agent.json5"])
def test_deploy_configs_load_and_match_what_compose_writes(name, tmp_path):
    import zenoh

    path = DEPLOY / "zenoh" / name
    conf = zenoh.Config.from_file(str(path))
    assert _get(conf, "scouting/multicast/enabled") is False
    assert _get(conf, "transport/link/tx/lease") == 3000
    assert _get(conf, "transport/link/tx/keep_alive") == 4
    assert _get(conf, "transport/link/tx/queue/size/real_time") == 16
    assert _get(conf, "transport/link/rx/max_message_size") == 65536
    if name == "router.json5":
        assert _get(conf, "mode") == "router"
        assert _get(conf, "listen/endpoints") == ["tcp/[::]:7447"]
        assert _get(conf, "timestamping/enabled")["router"] is True
    else:
        assert _get(conf, "mode") == "client"
        assert _get(conf, "connect/endpoints") == ["tcp/router:7447"]
        assert _get(conf, "connect/exit_on_failure") is False
        assert _get(conf, "connect/retry")["period_init_ms"] == 500
        assert _get(conf, "connect/timeout_ms") == 30000
    # Only keys we override, each explained: every line that sets a value belongs
    # to a run of such lines right after a /// comment.
    text = path.read_text()
    explained = False
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("///"):
            explained = True
        elif re.fullmatch(r"\w+: [^{].*,|\w+: \{.*\},", s):
            assert explained, f"{name}: {s!r} has no /// comment"
        else:
            explained = False
    assert compose.CONFIGS[name] == text, "deploy/zenoh and world/compose.py disagree"
    assert main(["compose", "circle", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "zenoh" / name).read_text() == text


def test_hand_written_compose_file_has_the_same_shape():
    doc = check_shape(DEPLOY / "docker-compose.yml", load_scenario("circle"))
    assert doc["services"]["world"]["build"]["dockerfile"] == "deploy/Dockerfile"
    assert (DEPLOY / doc["services"]["world"]["build"]["context"] / "deploy/Dockerfile").is_file()
    assert any(k.startswith("x-") for k in doc), "shared blocks as x- extensions"


def test_dockerfile_essentials():
    text = (DEPLOY / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim\b", text, re.M)
    # the wheel is built with a compiler (protocol._fast) in a stage of its own, and the
    # image installs it and checks that the compiled kernel is the one in use
    assert re.search(r"^COPY pyproject\.toml setup\.py README\.md /src/", text, re.M)
    assert re.search(r"^RUN pip wheel .*--no-deps .*/src", text, re.M)
    assert re.search(r"^COPY --from=build /wheels /wheels", text, re.M)
    assert re.search(r"^RUN pip install /wheels/zfleet-\*\.whl\b", text, re.M)
    assert "d.kernel() == 'c'" in text
    assert re.search(r"^USER (?!root)\w+", text, re.M)
    assert 'ENTRYPOINT ["zfleet"]' in text
    assert "/scenarios" in text


def _compose_cli() -> list[str] | None:
    for cmd in (["docker", "compose"], ["docker-compose"]):
        if shutil.which(cmd[0]) is None:
            continue
        try:
            r = subprocess.run([*cmd, "version"], capture_output=True, timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            continue
        # docker-compose 1.x (Debian's package) predates the Compose Specification
        # (a top-level `name`, no `version`) and rejects valid files: v2 only.
        m = re.search(rb"version v?(\d+)\.", r.stdout)
        if r.returncode == 0 and m and int(m.group(1)) >= 2:
            return cmd
    return None


@pytest.mark.skipif(_compose_cli() is None,
                    reason="no Compose v2 here (`docker compose` plugin or docker-compose "
                           ">= 2), so compose's own validation cannot run")
@pytest.mark.parametrize("which", ["generated", "hand-written"])
def test_docker_compose_config_accepts_the_files(which, mixed, tmp_path):
    if which == "generated":
        assert main(["compose", str(mixed), "--out", str(tmp_path)]) == 0
        path = tmp_path / "docker-compose.yml"
    else:
        path = DEPLOY / "docker-compose.yml"
    r = subprocess.run([*_compose_cli(), "-f", str(path), "config", "--format", "json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    cfg = json.loads(r.stdout)
    assert cfg["services"]["router"]["image"].startswith("eclipse/zenoh:1.10.")
    assert all("network_mode" not in s for s in cfg["services"].values())



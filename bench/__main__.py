"""``python -m bench``: run the benchmarks and rewrite their sections of docs/benchmarks.md.

Each benchmark owns the text between ``<!-- bench:NAME -->`` and
``<!-- /bench:NAME -->`` in the file; everything outside the markers (the
intro, the runtime section, anything written by hand) is kept as it is. A
missing file is created with the intro and the sections; a missing section is
appended at the end.

Options: ``--only NAME`` (repeatable) runs one benchmark and rewrites only its
section; ``--quick`` runs fewer repeats and shorter scenarios (the section then
says so); ``--no-write`` prints the sections instead of writing the file.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench import decision, runtime, sim

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "benchmarks.md"

BENCHES = {decision.NAME: (decision, "Decision function"), sim.NAME: (sim, "Simulator"),
           runtime.NAME: (runtime, "Runtime (agent processes over Zenoh)")}

INTRO = """\
# Benchmarks

How fast the pieces of zfleet that run in every control period are, measured by
`make bench` (`python -m bench`, a few minutes on two cores). The tables between
the `<!-- bench:… -->` markers below are rewritten by each run, together with the
machine and the date they were measured on; everything else in this file is
written by hand and kept as it is (`python -m bench --only decision` or
`--only sim` refreshes one section, `--quick` gives rough figures fast).

Targets:

- `protocol.decision.decide()`: ≤ 20 µs per call with 8 neighbours, so that a
  class-A agent's whole decision is a small part of a 10 ms control period even
  in a crowd. Measured two ways: on a synthetic stress mix that puts every
  neighbour inside its safe-speed band at once, and on calls replayed from
  simulations of the bundled fleets (with a longer R_c for 8 and 16 neighbours,
  which the bundled 1.25 m never gives).
- `world.sim.simulate()`: ≤ 3 s for the 30-agent reference scenario (150 s
  simulated, controls every 10 ms), and at least twice as fast as a plain numpy
  implementation of the same simulator on the same scenario
  (`bench/numpy_baseline.py`, a baseline kept for this comparison only).

All figures are wall-clock times of single-threaded CPython code; expect ±10 %
between runs on a shared machine.
"""

def machine() -> str:
    try:
        cores = subprocess.run(["nproc"], capture_output=True, text=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        cores = str(os.cpu_count())
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.strip()
        rev = f"`{rev}`" + (" + local changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        rev = "unknown"
    date = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    try:
        load = f"; load average {os.getloadavg()[0]:.2f} when it started"
    except OSError:
        load = ""
    from protocol.decision import kernel

    return (f"Measured {date} on {model}, `nproc` = {cores}{load}; Python "
            f"{platform.python_version()}, numpy {np.__version__}; commit {rev}; "
            f"`decide()`'s searches on the `{kernel()}` kernel.")


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"


def _block(name: str, body: str) -> str:
    start, end = _markers(name)
    return f"{start}\n{body.rstrip()}\n{end}"


def render(text: str | None, sections: dict[str, str]) -> str:
    """The document with each named section's marked block replaced by its body."""
    if text is None:
        parts = [INTRO]
        for name, (_mod, title) in BENCHES.items():
            body = sections.get(name, "*Not run yet: `python -m bench --only " + name + "`.*")
            parts.append(f"## {title}\n\n{_block(name, body)}\n")
        return "\n".join(parts).rstrip("\n") + "\n"
    for name, body in sections.items():
        start, end = _markers(name)
        pat = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
        block = _block(name, body)
        if pat.search(text):
            text = pat.sub(lambda _m, b=block: b, text, count=1)
        else:
            title = BENCHES[name][1]
            text = text.rstrip("\n") + f"\n\n## {title}\n\n{block}\n"
    return text


def main(argv: list[str] | None = None) -> int:
    from protocol.decision import kernel_from_env

    kernel_from_env(os.environ)  # ZFLEET_KERNEL=python: the figures of the reference
    ap = argparse.ArgumentParser(
        prog="python -m bench",
        description="Run the benchmarks and rewrite their sections of docs/benchmarks.md.")
    ap.add_argument("--only", action="append", choices=sorted(BENCHES), metavar="NAME",
                    help=f"run only this benchmark ({', '.join(BENCHES)}); repeatable")
    ap.add_argument("--quick", action="store_true",
                    help="fewer repeats and shorter scenarios (rough figures)")
    ap.add_argument("--no-write", action="store_true",
                    help="print the sections instead of rewriting the file")
    ap.add_argument("--output", type=Path, default=DOC,
                    help=f"file to rewrite (default: {DOC.relative_to(ROOT)})")
    args = ap.parse_args(argv)

    names = args.only or list(BENCHES)
    t0 = time.perf_counter()
    info = machine()
    sections = {}
    for name in names:
        mod = BENCHES[name][0]
        print(f"[bench] {name}{' (quick)' if args.quick else ''}", file=sys.stderr, flush=True)
        t1 = time.perf_counter()
        body = mod.run(quick=args.quick)
        took = time.perf_counter() - t1
        note = " Quick run (`--quick`): rough figures." if args.quick else ""
        sections[name] = f"{info}{note} This section took {took:.0f} s to measure.\n\n{body}"
    if args.no_write:
        for name, body in sections.items():
            print(_block(name, body) + "\n")
    else:
        out: Path = args.output
        old = out.read_text() if out.exists() else None
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(render(old, sections))
        print(f"[bench] wrote {out}", file=sys.stderr)
    print(f"[bench] done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The ``zfleet`` console script: sim, run, agent, world, validate, compose.

Exit codes (interfaces.md §1): 0 the run completed, whatever its safety figures
say; 2 bad input, with a message naming the field; 1 anything else.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import sys
import time
from datetime import datetime
from pathlib import Path

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_BAD_INPUT = 2


def default_out(name: str, mode: str) -> Path:
    """A fresh folder under runs/ named after the time, the mode and the scenario. The
    scenario's name is free text: only letters, digits, '.', '_' and '-' of it are kept,
    so that a name such as "../../x" cannot put the outputs outside runs/."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip(".-")[:64] or "scenario"
    base = Path("runs") / f"{stamp}-{mode}-{slug}"
    out = base
    k = 1
    while out.exists():
        k += 1
        out = Path(f"{base}-{k}")
    return out


def prepare_out(out: Path, create: bool = True) -> str | None:
    """Check (and, with ``create``, make) the output folder before a run, so that a bad
    ``--out`` is refused at once instead of after the run, whose results it would lose.
    Without ``create`` only the nearest existing folder on the way is checked (the
    world process: a run that never starts leaves no empty folder). Returns what is
    wrong with it, or None."""
    try:
        if out.exists() and not out.is_dir():
            return "exists and is not a folder"
        if create:
            out.mkdir(parents=True, exist_ok=True)
            probe = out
        else:
            probe = next(p for p in (out, *out.absolute().parents) if p.exists())
            if not probe.is_dir():
                return f"{probe} is not a folder"
    except OSError as e:  # a parent we may not search, a name too long, a read-only fs
        return f"cannot create the output folder: {e.strerror or e}"
    if not os.access(probe, os.W_OK | os.X_OK):
        return ("the output folder is not writable" if probe == out
                else f"cannot create it: {probe} is not writable")
    return None


def write_or_keep(world, out: Path, summary: dict, plots: bool) -> str | None:
    """``world.write_outputs``; if that fails after all (disk full, folder removed
    during the run), the summary goes to stdout so that the run is not lost, and
    the reason is returned."""
    try:
        world.write_outputs(out, summary, plots=plots)
    except OSError as e:
        print(json.dumps(summary, indent=2))
        return f"cannot write the outputs: {e} (the summary is above)"
    return None


class ProgressLine:
    """One status line on stderr: redrawn in place on a terminal, a line every few
    seconds otherwise (CI logs), silent for runs shorter than ``after`` seconds."""

    def __init__(self, stream=sys.stderr, after: float = 2.0) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()
        self.after = after
        self.last = 0.0
        self.drawn = False

    def __call__(self, t: float, duration: float, dmin: float, arrived: int, n_a: int,
                  extra: str = "") -> None:
        now = time.perf_counter()
        if now - self.t0 < self.after:
            return
        if not self.tty and now - self.last < 5.0:
            return
        self.last = now
        frac = min(1.0, t / duration) if duration > 0 else 1.0
        bar = "#" * int(frac * 24)
        dm = f"{dmin:.3f}" if dmin != float("inf") else "  -  "
        line = (f"[{bar:<24}] t={t:7.1f}/{duration:.0f} s  min dist {dm} m  "
                f"arrived {arrived}/{n_a}{extra}")
        if self.tty:
            self.stream.write("\r" + line)
            self.drawn = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()


def _add_scenario_args(p: argparse.ArgumentParser, out: bool = True) -> None:
    p.add_argument("scenario", nargs="?", default=None,
                   help="TOML file or bundled scenario name (default: paper-20-classB)")
    if out:
        p.add_argument("--out", type=Path, default=None,
                       help="output folder (default: a new folder under runs/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field by dotted path with a TOML value; repeatable")


def _load(args: argparse.Namespace):
    from protocol.scenario import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    print_advisories(sc)
    return sc


def print_advisories(sc) -> None:
    """A valid scenario's notes (protocol.scenario.advisories) on stderr, and one when
    the install has no compiled kernel (slow, and otherwise silent)."""
    from protocol.decision import kernel_built
    from protocol.scenario import advisories

    for path, msg in advisories(sc):
        print(f"note: {path}: {msg}", file=sys.stderr)
    if not kernel_built():
        print("note: protocol._fast was not built at install (no C compiler then): "
              "decide() runs its pure-Python reference, the same decisions about 5x slower "
              "in a crowd with a class-B; reinstall with a C compiler (make install) to "
              "build it", file=sys.stderr)


def _short_line(r: dict) -> str:
    """One agent of summary["not_converged"], for the closing lines of a run."""
    first = r.get("first_arrival")
    how = "never home" if first is None else f"home at {first:.1f} s, then off"
    if r.get("stopped"):
        how = f"{r['stopped']}, {how}"
    near = ("nothing near" if r.get("nearest") is None
            else f"{r['nearest']} {r['nearest_distance']:.2f} m away")
    taken = r.get("goal_taken_by")
    if taken is not None:
        near += (f"; {taken} stands {r['goal_taken_distance']:.2f} m from its goal, "
                 f"nearer than d_m")
    return f"{r['id']} {r['final_distance_to_goal']:.2f} m off ({how}; {near})"


def _print_outcome(summary: dict, out: Path) -> None:
    md = summary["min_distance"]
    print(f"{summary['scenario']} ({summary['mode']}): collisions {summary['collisions']}, "
          f"violations {summary['violations']}, converged {summary['converged']}/"
          f"{summary['agents']['A']}, min distance AA {md['AA']} AB {md['AB']}, "
          f"time to converge {summary['time_to_converge']}")
    short = summary.get("not_converged") or []
    if short:
        print("not home: " + "; ".join(_short_line(r) for r in short))
    un = summary.get("uncounted") or {}
    if un.get("violations"):
        print(f"not counted: {un['violations']} pair(s) within d_m in which no body avoids "
              f"(a class-B and a robot a fault had stopped; {un['collisions']} touching), "
              f"closest {un['min_distance']:.3f} m: {', '.join(un['violation_pairs'])}")
    _warn_if_late(summary)
    print(f"outputs in {out}")


# A real-time run whose controls were this often late says so: its figures are then
# about the machine or the links as much as the protocol (summary.json: late_controls).
_LATE_WARN = 0.05


def _warn_if_late(summary: dict) -> None:
    rt = summary.get("runtime") or {}
    if summary.get("mode") != "run" or summary.get("pacing") == "lockstep":
        return
    missed = rt.get("deadline_misses") or 0
    periods = missed + (rt.get("control_steps") or 0)
    if periods and missed / periods > _LATE_WARN:
        print(f"warning: {missed} of {periods} control periods ({100 * missed / periods:.0f} %) "
              f"had no control in time, so the world held, braked or played a plan "
              f"(late_controls in summary.json); at {summary.get('pacing', 'this pace')} "
              f"this machine or these links could not keep up: a lower --speed, or "
              f"--lockstep, gives the protocol's own figures", file=sys.stderr)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def cmd_sim(args: argparse.Namespace) -> int:
    from world.sim import simulate

    sc = _load(args)
    out = args.out or default_out(sc.name, "sim")
    bad = prepare_out(out)
    if bad:
        print(f"error: --out {out}: {bad}", file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = ProgressLine()
    # SIGTERM as Ctrl-C: "interrupted", exit 1 (interfaces.md), not death by signal (143)
    old_term = signal.signal(signal.SIGTERM, _interrupt)
    try:
        res = simulate(sc, progress=progress)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        progress.close()
    bad = write_or_keep(res.world, out, res.summary, not args.no_plots)
    if bad:
        print(f"error: --out {out}: {bad}", file=sys.stderr)
        return EXIT_ERROR
    _print_outcome(res.summary, out)
    return EXIT_OK


def cmd_validate(args: argparse.Namespace) -> int:
    from protocol.scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(args.scenario, args.overrides)
    except ScenarioError as exc:
        for path, msg in exc.problems:
            print(f"error: {path}: {msg}", file=sys.stderr)
        print(f"{len(exc.problems)} problem(s) found", file=sys.stderr)
        return EXIT_BAD_INPUT
    print_advisories(sc)
    print(f"{args.scenario or 'default scenario'}: ok")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="zfleet",
        description="Fleets of unicycle robots coordinating over Zenoh (Panagou's protocol).")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("sim", help="simulate a scenario in one process (deterministic)")
    _add_scenario_args(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("validate", help="check a scenario file; exit 2 on any problem")
    _add_scenario_args(p, out=False)
    p.set_defaults(func=cmd_validate)

    _add_runtime_commands(sub)
    return parser


def _add_runtime_commands(sub) -> None:
    """Commands of the distributed runtime, registered when their modules exist."""
    try:
        from world import launcher
    except ImportError:  # pragma: no cover - during bring-up only
        launcher = None
    if launcher is not None:
        launcher.add_commands(sub)


def main(argv: list[str] | None = None) -> int:
    from protocol.decision import kernel_from_env
    from protocol.scenario import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        logging.getLogger(__name__).debug("decide()'s searches on the %s kernel",
                                          kernel_from_env(os.environ))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return int(args.func(args) or 0)
    except ScenarioError as e:
        for path, msg in e.problems:
            print(f"error: {path}: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_ERROR  # not completed: interfaces.md's "1 anything else"
    except BrokenPipeError:
        return EXIT_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""A Zenoh router in a Python process: ``python -m deploy.router``.

Compose fleets use the official ``eclipse/zenoh`` image; this is for places
without it (tests in network namespaces, the secure profile's tests, a laptop).
Same flags as the zenoh examples (``-c -l -e --cfg``); runs until SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading


def main(argv: list[str] | None = None) -> int:
    import zenoh

    from agent.net import add_zenoh_args, config_from_args

    p = argparse.ArgumentParser(prog="python -m deploy.router", description=__doc__.splitlines()[0])
    add_zenoh_args(p)
    args = p.parse_args(argv)
    args.mode = args.mode or "router"
    if not args.listen and not args.config:
        args.listen = ["tcp/0.0.0.0:7447"]
    zenoh.init_log_from_env_or("error")
    try:
        conf = config_from_args(args, default_mode="router")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    with zenoh.open(conf) as session:
        print(f"router {session.info.zid()} up", flush=True)
        done.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())

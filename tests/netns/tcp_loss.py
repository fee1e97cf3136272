"""How late small periodic messages arrive over TCP under random loss, per kernel
setting: the measurement behind the harness's thin-stream settings
(netns_harness.THIN_SYSCTLS; docs/multihost.md, "Thin-stream TCP").

Not a test (it runs for minutes and needs root): two network namespaces joined by a
veth pair, nftables dropping ``--loss`` % of the client's packets in and out (or of
each side's incoming ones, ``--drop-at receivers``), and
``--streams`` TCP connections each carrying a ``--size``-byte message every
``--period`` seconds both ways, the shape of the fleet's pose and control streams.
A message's lateness is measured from when it was due to be sent, so a sender held
up by a full socket buffer counts too. Prints one JSON line per direction.

    sudo .venv/bin/python tests/netns/tcp_loss.py --variant quickack+thin+rtomax \
        --drop-at receivers --seconds 120

(the docs' "thin-stream settings" are ``quickack+thin+rtomax``, their "kernel
defaults" ``base``; docs/multihost.md's table is 120 s runs of both, with both
``--drop-at`` placements).

Variants (joined with '+'): ``base`` (route rto_min only), ``quickack`` (route
quickack 1: no delayed ACKs), ``thin`` (net.ipv4.tcp_thin_linear_timeouts=1),
``rtomax`` (net.ipv4.tcp_rto_max_ms=1000, Linux 6.15+).
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

A, B = "zfl-tcp-a", "zfl-tcp-b"
IP_A, IP_B = "10.78.0.1", "10.78.0.2"
PORT = 7600
VARIANTS = {"base", "quickack", "thin", "rtomax"}
RTO_MAX = Path("/proc/sys/net/ipv4/tcp_rto_max_ms")


def sh(*cmd: str, check: bool = True, stdin: str | None = None) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, input=stdin)
    if check and r.returncode:
        raise SystemExit(f"{' '.join(cmd)}: exit {r.returncode}: {r.stderr.strip()}")
    return r


def _exact(sock: socket.socket, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        part = sock.recv(n - len(buf))
        if not part:
            return None
        buf += part
    return buf


def _stream(sock: socket.socket, args: argparse.Namespace, t0: float | None,
            lat: list) -> None:
    """Send on a thread (to schedule), receive here, until the run's end. The server
    reads the run's start (``t0``) as the stream's first 8 bytes, on the stream's own
    thread: a stream whose first segment is in backoff must hold up no other."""
    if t0 is None:
        start = _exact(sock, 8)
        if start is None:
            return
        (t0,) = struct.unpack("!d", start)
    n = _count(args)
    end = t0 + n * args.period
    pad = b"\0" * (args.size - 8)

    def send() -> None:
        for k in range(n):
            due = t0 + k * args.period
            time.sleep(max(0.0, due - time.monotonic()))
            try:
                sock.sendall(struct.pack("!d", due) + pad)
            except OSError as e:
                print(f"stream send: {e}", file=sys.stderr)
                return

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    # One deadline for the whole stream, 60 s past its last message: a stall longer
    # ends it. (A timeout per call could add up past the caller's own bound.)
    deadline = end + 60

    def left() -> float:
        return max(0.1, deadline - time.monotonic())

    sock.settimeout(left())
    try:
        for _ in range(n):
            sock.settimeout(left())
            msg = _exact(sock, args.size)
            if msg is None:
                print("stream: the peer closed early", file=sys.stderr)
                return
            (due,) = struct.unpack("!d", msg[:8])
            lat.append(time.monotonic() - due)
        # Half-close only once this side has sent everything AND received everything,
        # then read to the peer's FIN: a FIN then means "all yours arrived", so no side
        # exits (leaving an orphan socket to retransmit, or not) with data in flight.
        sender.join(timeout=left())
        sock.shutdown(socket.SHUT_WR)
        sock.settimeout(left())
        if sock.recv(1):
            print("stream: more than the expected messages", file=sys.stderr)
    except OSError as e:
        print(f"stream receive: {e}", file=sys.stderr)


def _count(args: argparse.Namespace) -> int:
    """Messages per stream and direction."""
    return max(1, round(args.seconds / args.period))


def peer(args: argparse.Namespace) -> None:
    """One side, inside its namespace: accept or open the streams, measure, print."""
    socks = []
    if args.role == "serve":
        ls = socket.create_server((IP_A, PORT), backlog=args.streams)
        ls.settimeout(120)  # SYNs back off under loss, but a client that died is not coming
        print("ready", flush=True)
        for _ in range(args.streams):
            socks.append(ls.accept()[0])
        ls.close()
        t0 = None
    else:
        for _ in range(args.streams):
            # SYNs go again at 1, 3, 7, 15 s: under 20 % loss a 10 s timeout failed
            socks.append(socket.create_connection((IP_A, PORT), timeout=60))
        t0 = time.monotonic() + 1.0  # CLOCK_MONOTONIC is shared by namespaces
        for s in socks:
            s.sendall(struct.pack("!d", t0))
    for s in socks:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    lats: list[list[float]] = [[] for _ in socks]
    threads = [threading.Thread(target=_stream, args=(s, args, t0, lat))
               for s, lat in zip(socks, lats, strict=True)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    all_ = sorted(x for lat in lats for x in lat)
    n = len(all_)

    def q(p: float) -> float:
        return round(all_[min(n - 1, int(p * n))], 4) if n else float("nan")

    direction = "to client" if args.role == "connect" else "to server"
    print(json.dumps({"direction": direction, "received": n,
                      "expected": args.streams * _count(args),
                      "late_over_1s": sum(x > 1.0 for x in all_),
                      "late_over_40ms": sum(x > 0.04 for x in all_), "p50": q(0.5),
                      "p90": q(0.9),
                      "p99": q(0.99), "p999": q(0.999), "max": round(all_[-1], 4) if n
                      else None}))


def run(args: argparse.Namespace) -> int:
    parts = set(args.variant.split("+"))
    if not parts <= VARIANTS:
        print(f"--variant: unknown {sorted(parts - VARIANTS)}; known {sorted(VARIANTS)}",
              file=sys.stderr)
        return 2
    if "rtomax" in parts and not RTO_MAX.exists():
        print(f"--variant rtomax: needs Linux 6.15 or later (no {RTO_MAX} here)",
              file=sys.stderr)
        return 2
    for ns in (A, B):
        sh("ip", "netns", "del", ns, check=False)
    peers: list[subprocess.Popen] = []
    try:
        sh("ip", "netns", "add", A)
        sh("ip", "netns", "add", B)
        sh("ip", "link", "add", "zfl-tcp-va", "netns", A, "type", "veth", "peer", "name",
           "zfl-tcp-vb", "netns", B)
        for ns, dev, ip in ((A, "zfl-tcp-va", IP_A), (B, "zfl-tcp-vb", IP_B)):
            sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
            route = ["rto_min", args.rto_min]
            if "quickack" in parts:
                route += ["quickack", "1"]
            sh("ip", "-n", ns, "route", "replace", "10.78.0.0/24", "dev", dev, "proto",
               "kernel", "scope", "link", "src", ip, *route)
            if "thin" in parts:
                sh("ip", "netns", "exec", ns, "sysctl", "-q", "-w",
                   "net.ipv4.tcp_thin_linear_timeouts=1")
            if "rtomax" in parts:
                sh("ip", "netns", "exec", ns, "sysctl", "-q", "-w",
                   "net.ipv4.tcp_rto_max_ms=1000")
        # --drop-at client: the client's input and output hooks, as the netns harness
        # did until 2026-12-24 (a drop on output is an error the sender's TCP sees);
        # receivers: each side's input hook, so neither sender knows, as on the wire
        where = {"client": ((B, "input"), (B, "output")),
                 "receivers": ((B, "input"), (A, "input"))}[args.drop_at]
        for ns, hook in where:
            sh("ip", "netns", "exec", ns, "nft", "-f", "-", stdin=(
                f"table inet zf_loss_{hook} {{\n  chain c {{ type filter hook {hook} "
                f"priority 0; numgen random mod 100 < {args.loss} drop; }}\n}}"))
        common = [f"--{k.replace('_', '-')}={v}" for k, v in
                  (("seconds", args.seconds), ("streams", args.streams),
                   ("size", args.size), ("period", args.period))]
        server = subprocess.Popen(["ip", "netns", "exec", A, sys.executable, __file__,
                                   "--role", "serve", *common], stdout=subprocess.PIPE,
                                  text=True)
        peers.append(server)
        if server.stdout.readline().strip() != "ready":
            print("the server did not start listening", file=sys.stderr)
            return 1
        client = subprocess.Popen(["ip", "netns", "exec", B, sys.executable, __file__,
                                   "--role", "connect", *common], stdout=subprocess.PIPE,
                                  text=True)
        peers.append(client)
        outs = [p.communicate(timeout=args.seconds + 180)[0] for p in (client, server)]
        for out in outs:
            for line in out.splitlines():
                print(json.dumps({"variant": args.variant, "loss": args.loss,
                                  "drop_at": args.drop_at,
                                  **json.loads(line)}))
        return max(client.returncode, server.returncode)
    finally:
        for p in peers:  # on a timeout or ^C: nothing left running in the namespaces
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        for ns in (A, B):
            sh("ip", "netns", "del", ns, check=False)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="base", help="'+'-joined: " + ", ".join(
        sorted(VARIANTS)))
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--loss", type=int, default=20, help="%% dropped each way")
    ap.add_argument("--drop-at", choices=("client", "receivers"), default="client",
                    help="client: its input and output (the netns harness until "
                    "2026-12-24); receivers: each side's input (lost on the wire)")
    ap.add_argument("--streams", type=int, default=32)
    ap.add_argument("--size", type=int, default=300, help="bytes per message")
    ap.add_argument("--period", type=float, default=0.05, help="s between messages")
    ap.add_argument("--rto-min", default="10ms")
    ap.add_argument("--role", choices=("serve", "connect"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.size < 8 or not 0 < args.loss < 100:
        ap.error("--size must be >= 8 and --loss in 1..99")
    if args.role:
        peer(args)
        return 0
    return run(args)


if __name__ == "__main__":
    sys.exit(main())

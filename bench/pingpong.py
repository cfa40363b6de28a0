"""The floor under a lockstep exchange: a bare two-process ping-pong over TCP loopback.

Usage::

    python bench/pingpong.py --json [--links 1,5] [--rounds 5000]

One process plays the world (sends a 120-byte "state" on each of N links, then waits for every
answer), a forked one plays the flight controllers (waits for all N states, answers 60 bytes
on each). Nothing else happens: no parsing, no control. The round trip per exchange is what
any lockstep between two processes pays on this machine before doing any work; the full
stack's exchange (world and heli-fcs, docs/performance.md) pays it plus its own Python work.

Each case runs twice: processes free to run on any core, and both pinned to core 0 (a wake-up
across cores costs more than one on the same core on this VM).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import sys
import time

STATE = b"s" * 120
ANSWER = b"a" * 60


def _receive_from_all(conns: list[socket.socket]) -> None:
    """Wait until every connection has delivered something (one message each)."""
    got = set()
    while len(got) < len(conns):
        for c in select.select(conns, [], [])[0]:
            if c.recv(4096):
                got.add(c)


def _controllers(ports: list[int], rounds: int) -> None:
    conns = [socket.create_connection(("127.0.0.1", port)) for port in ports]
    for c in conns:
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    for _ in range(rounds):
        _receive_from_all(conns)
        for c in conns:
            c.sendall(ANSWER)


def exchange_us(links: int, rounds: int, pinned: bool) -> dict:
    """Round trips of ``links`` states and answers; median and p99 us per exchange (blocks of 100)."""
    listeners = []
    for _ in range(links):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        listeners.append(s)
    ports = [s.getsockname()[1] for s in listeners]
    if pinned:
        os.sched_setaffinity(0, {0})
    child = os.fork()
    if child == 0:
        try:
            _controllers(ports, rounds)
        finally:
            os._exit(0)
    conns = [s.accept()[0] for s in listeners]
    for c in conns:
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    blocks = []
    start = time.perf_counter()
    for r in range(rounds):
        for c in conns:
            c.sendall(STATE)
        _receive_from_all(conns)
        if r % 100 == 99:
            now = time.perf_counter()
            blocks.append((now - start) / 100 * 1e6)
            start = now
    os.waitpid(child, 0)
    for s in [*conns, *listeners]:
        s.close()
    if pinned:
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    blocks.sort()
    return {"links": links, "pinned_to_one_core": pinned, "rounds": rounds,
            "median_us": round(statistics.median(blocks), 1),
            "p99_us": round(blocks[min(len(blocks) - 1, int(0.99 * len(blocks)))], 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--links", default="1,5", help="comma-separated link counts (5: 4 followers and the leader)")
    parser.add_argument("--rounds", type=int, default=5000)
    args = parser.parse_args(argv)
    cases = [exchange_us(int(n), args.rounds, pinned) for n in args.links.split(",") for pinned in (False, True)]
    if args.json:
        json.dump({"benchmark": "pingpong", "cases": cases}, sys.stdout, indent=2)
        print()
    else:
        for c in cases:
            where = "one core" if c["pinned_to_one_core"] else "free"
            print(f"{c['links']} link(s), {where}: {c['median_us']} us per exchange (p99 {c['p99_us']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

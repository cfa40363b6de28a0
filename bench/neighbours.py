"""Benchmark of the neighbour-state layer: publish -> wait_for latency over loopback Zenoh.

Usage::

    python bench/neighbours.py            # a table
    python bench/neighbours.py --json     # one JSON object
    python bench/neighbours.py --samples 5000 --inprocess

Three processes, as deployed: the router (``python -m gcs_tools.fleet.router``), vehicle 1 (this
process) and vehicle 2 (an echo subprocess). Per sample ``k`` (``t_us = 5000 k``), lockstep
ping-pong: vehicle 1 publishes its 92-byte state for ``t_us`` and waits for vehicle 2's;
vehicle 2 waits for vehicle 1's, then publishes its own. Reported, over ``--samples`` samples
after 200 warm-up exchanges:

- ``one_way_us``: from vehicle 1's ``publish`` call to vehicle 2's ``wait_for`` returning (both
  stamped with ``time.monotonic_ns``, one system-wide clock);
- ``round_trip_us``: vehicle 1's publish -> its ``wait_for`` returning with vehicle 2's answer,
  i.e. the wall time one lockstep neighbour exchange costs.

``--inprocess`` also runs the same exchange with router and both links in this one process
(vehicle 2 in a thread; all three share one GIL).

``--secure`` also runs the processes' exchange with Zenoh security (``docs/security.md``): a
2-follower fleet file with generated credentials, access control and the router's audit, over
``tcp/`` (``acl``) and over ``tls/`` (``acl+tls``).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from fcs.neighbours import NeighbourLink
from gcs_tools.fleet.router import start_router

TICK_US = 5_000
WARMUP = 200


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _state(k: int, sender: int) -> np.ndarray:
    return np.full(9, float(k)) + sender / 3.0


def _link(system_id: int, endpoint: str, prefix: str) -> NeighbourLink:
    """A link to ``endpoint``; ``prefix`` a fleet file's path: that fleet's link (its router, credentials)."""
    if prefix.endswith(".toml"):
        from heliform.fleet import load_fleet

        return NeighbourLink(system_id, load_fleet(prefix))
    return NeighbourLink(system_id, prefix=prefix, connect=[endpoint])


def _secure_fleet(directory: Path, endpoint: str, tls: bool) -> Path:
    """A 2-follower fleet file at ``endpoint``'s port with its security folder (all in ``directory``)."""
    from gcs_tools.fleet.launcher import write_fleet_file
    from gcs_tools.fleet.secure import secure_fleet
    from gcs_tools.fleet.up import idle_scenario

    scenario = idle_scenario(directory / "idle2.toml", 2)
    path = write_fleet_file(directory / "fleet.toml", str(scenario), name=f"bench{os.getpid()}",
                            zenoh_port=int(endpoint.rsplit(":", 1)[1]))
    secure_fleet(path, directory / "zenoh-secure", tls=tls, apply=True)
    return path


def echo(endpoint: str, prefix: str, count: int) -> list[int]:
    """Vehicle 2: for each sample wait for vehicle 1's state, stamp the arrival, answer."""
    arrivals = [0] * count
    with _link(2, endpoint, prefix) as link:
        link.subscribe([1])
        if not link.wait_alive([1], 10.0):
            raise SystemExit("echo: vehicle 1 never came up")
        for k in range(count):
            if not link.wait_for(k * TICK_US, 10.0):
                raise SystemExit(f"echo: no sample for k = {k}")
            arrivals[k] = time.monotonic_ns()
            link.publish(k * TICK_US, _state(k, 2))
    return arrivals


def _drive(link: NeighbourLink, count: int) -> tuple[list[int], list[int]]:
    sends, returns = [0] * count, [0] * count
    for k in range(count):
        sends[k] = time.monotonic_ns()
        link.publish(k * TICK_US, _state(k, 1))
        if not link.wait_for(k * TICK_US, 10.0):
            raise RuntimeError(f"no answer for k = {k}: missing {link.missing()}")
        returns[k] = time.monotonic_ns()
    return sends, returns


def _stats(ns: np.ndarray) -> dict[str, float]:
    us = ns[WARMUP:] / 1e3
    return {
        "median": round(float(np.median(us)), 1),
        "p99": round(float(np.percentile(us, 99)), 1),
        "max": round(float(us.max()), 1),
    }


def _summary(sends: list[int], arrivals: list[int], returns: list[int]) -> dict[str, object]:
    s, a, r = (np.array(v, dtype=np.int64) for v in (sends, arrivals, returns))
    return {"one_way_us": _stats(a - s), "round_trip_us": _stats(r - s)}


def bench_processes(samples: int, security: str | None = None) -> dict[str, object]:
    """Router and vehicle 2 as subprocesses; vehicle 1 here (``security``: None, "acl" or "acl+tls")."""
    endpoint, prefix, count = _free_endpoint(), f"heliform/bench{os.getpid()}", samples + WARMUP
    with tempfile.TemporaryDirectory() as tmp:
        if security is not None:
            prefix = str(_secure_fleet(Path(tmp), endpoint, tls=security == "acl+tls"))
        return _bench_processes(endpoint, prefix, count)


def _bench_processes(endpoint: str, prefix: str, count: int) -> dict[str, object]:
    where = ["--fleet", prefix] if prefix.endswith(".toml") else ["--listen", endpoint]
    router = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.fleet.router", *where],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        if not router.stdout.readline().startswith("ready"):
            raise RuntimeError("router did not come up")
        peer = subprocess.Popen(
            [sys.executable, __file__, "--echo", endpoint, prefix, str(count)], stdout=subprocess.PIPE, text=True
        )
        with _link(1, endpoint, prefix) as link:
            link.subscribe([2])
            if not link.wait_alive([2], 10.0):
                raise RuntimeError("echo process never came up")
            sends, returns = _drive(link, count)
        out, _ = peer.communicate(timeout=30)
        if peer.returncode != 0:
            raise RuntimeError(f"echo process failed ({peer.returncode})")
        arrivals = json.loads(out)
    finally:
        router.terminate()
        router.wait(10)
    return _summary(sends, arrivals, returns)


def bench_inprocess(samples: int) -> dict[str, object]:
    """Router, vehicle 1 and vehicle 2 (a thread) in this process."""
    endpoint, prefix, count = _free_endpoint(), f"heliform/benchin{os.getpid()}", samples + WARMUP
    result: dict[str, list[int]] = {}
    with start_router([endpoint]):
        thread = threading.Thread(target=lambda: result.update(arrivals=echo(endpoint, prefix, count)))
        thread.start()
        with NeighbourLink(1, prefix=prefix, connect=[endpoint]) as link:
            link.subscribe([2])
            if not link.wait_alive([2], 10.0):
                raise RuntimeError("echo thread never came up")
            sends, returns = _drive(link, count)
        thread.join(30)
    return _summary(sends, result["arrivals"], returns)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print it (a table, or JSON with ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--samples", type=int, default=2000, help="timed exchanges (after 200 warm-up)")
    parser.add_argument("--inprocess", action="store_true", help="also time router and links in one process")
    parser.add_argument("--secure", action="store_true",
                        help="also time the processes with access control (tcp) and with access control over TLS")
    parser.add_argument("--echo", nargs=3, metavar=("ENDPOINT", "PREFIX", "COUNT"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.echo:
        endpoint, prefix, count = args.echo
        print(json.dumps(echo(endpoint, prefix, int(count))))
        return 0
    results: dict[str, object] = {
        "samples": args.samples,
        "payload_bytes": 92,
        "cpus": os.cpu_count(),
        "eclipse_zenoh": metadata.version("eclipse-zenoh"),
        "processes": bench_processes(args.samples),
    }
    if args.inprocess:
        results["inprocess"] = bench_inprocess(args.samples)
    if args.secure:
        results["processes acl"] = bench_processes(args.samples, "acl")
        results["processes acl+tls"] = bench_processes(args.samples, "acl+tls")
    if args.json:
        print(json.dumps(results))
        return 0
    print(f"{args.samples} exchanges of 92-byte states over loopback Zenoh ({os.cpu_count()} CPUs), microseconds")
    print(f"{'setup':<22}{'what':<15}{'median':>9}{'p99':>9}{'max':>9}")
    for setup in ("processes", "inprocess", "processes acl", "processes acl+tls"):
        if setup in results:
            for what in ("one_way_us", "round_trip_us"):
                r = results[setup][what]
                print(f"{setup:<22}{what:<15}{r['median']:>9}{r['p99']:>9}{r['max']:>9}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The embedded Zenoh router: as a subprocess (ready line, clean stop on SIGTERM/SIGINT) and in process."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from fcs.neighbours import NeighbourLink, zenoh_config
from gcs_tools.fleet.router import start_router

ROOT = Path(__file__).resolve().parents[2]


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.fleet.router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT])
def test_the_router_process_prints_one_ready_line_serves_two_clients_and_exits_0_on_a_stop_signal(stop):
    first, second = free_endpoint(), free_endpoint()
    router = spawn("--listen", first, "--listen", second)
    try:
        ready = router.stdout.readline()
        assert ready.startswith("ready: zenoh router "), ready
        assert ready.rstrip().endswith(f"listening on {first} {second}")
        prefix = "heliform/routerproc"
        with (
            NeighbourLink(1, prefix=prefix, connect=[first]) as one,
            NeighbourLink(2, prefix=prefix, connect=[second]) as two,
        ):
            one.subscribe([2])
            two.subscribe([1])
            assert one.wait_alive([2], 5.0) and two.wait_alive([1], 5.0)
            two.publish(0, np.arange(9.0))
            assert one.wait_for(0, 2.0)
            assert one.neighbour_array([2]).tolist() == [list(np.arange(9.0))]
        start = time.perf_counter()
        router.send_signal(stop)
        out, err = router.communicate(timeout=5)
        assert time.perf_counter() - start < 2.0
    finally:
        router.kill()
        router.wait()
    assert router.returncode == 0, err
    assert out == ""  # the ready line was the only stdout line
    assert f"stopped by {stop.name}" in err


def test_the_router_process_exits_1_naming_the_endpoint_when_it_is_in_use():
    endpoint = free_endpoint()
    with start_router([endpoint]):
        result = subprocess.run(
            [sys.executable, "-m", "gcs_tools.fleet.router", "--listen", endpoint],
            capture_output=True,
            text=True,
            timeout=30,
            cwd=ROOT,
        )
    assert result.returncode == 1
    assert result.stdout == ""
    assert f"cannot listen on {endpoint}" in result.stderr


def test_the_router_process_takes_its_endpoints_from_a_fleet_file(tmp_path):
    endpoint = free_endpoint()
    fleet = tmp_path / "FLEET.toml"
    fleet.write_text(f'[fleet]\nname = "r"\nscenario = "paper"\n[zenoh]\nrouter_listen = ["{endpoint}"]\n')
    router = spawn("--fleet", str(fleet))
    try:
        assert router.stdout.readline().rstrip().endswith(f"listening on {endpoint}")
        router.send_signal(signal.SIGTERM)
        router.communicate(timeout=5)
    finally:
        router.kill()
        router.wait()
    assert router.returncode == 0


def test_a_router_connects_to_the_routers_its_fleet_file_names_and_relays_between_hosts(tmp_path):
    """[zenoh] router_connect: router B (from its fleet file) joins router A; a client of each
    exchanges a sample through both."""
    import zenoh

    from fcs.neighbours import zenoh_config

    a, b = free_endpoint(), free_endpoint()
    fleet = tmp_path / "FLEET.toml"
    fleet.write_text(f'[fleet]\nname = "r"\nscenario = "paper"\n[zenoh]\nrouter_listen = ["{b}"]\n'
                     f'router_connect = ["{a}"]\n')
    router_a, router_b = spawn("--listen", a), spawn("--fleet", str(fleet))
    try:
        assert router_a.stdout.readline().startswith("ready") and router_b.stdout.readline().startswith("ready")
        got: list[bytes] = []
        with zenoh.open(zenoh_config("client", connect=[a], connect_timeout_s=5)) as on_a, \
                zenoh.open(zenoh_config("client", connect=[b], connect_timeout_s=5)) as on_b:
            sub = on_b.declare_subscriber("test/x", lambda sample: got.append(sample.payload.to_bytes()))
            deadline = time.monotonic() + 10
            while not got and time.monotonic() < deadline:  # until the routers are joined
                on_a.put("test/x", b"across")
                time.sleep(0.1)
            sub.undeclare()
        assert got and got[0] == b"across"
    finally:
        for r in (router_a, router_b):
            r.kill()
            r.wait()


def test_an_in_process_router_accepts_clients_until_it_is_closed():
    endpoint = free_endpoint()
    router = start_router([endpoint])
    assert router.listen == (endpoint,)
    assert 1 <= len(router.zid) <= 32 and int(router.zid, 16) > 0  # hex, leading zeros not printed
    client = zenoh.open(zenoh_config("client", connect=[endpoint]))
    assert [str(z) for z in client.info.routers_zid()] == [router.zid]
    client.close()
    router.close()
    router.close()  # idempotent
    assert router.closed
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh_config("client", connect=[endpoint]))


def test_a_router_without_endpoints_is_refused():
    with pytest.raises(ValueError):
        start_router([])

"""The compose fleet on a real Docker engine: ``docker/compose.yaml`` (four followers) brought up with
``docker-compose`` from the image ``heliform:latest``, flown by ``heli-gcs`` on the host through the
published UDP 14550, crashed, killed, stopped, brought up again.

Marked ``docker``: not in the default run; ``python -m pytest -m docker`` (``.ci/run`` builds the image
first, then runs it as a step of its own). It skips with the reason when no engine can run here, and
fails instead under CI (``CI`` set). Tests run in file order on one fleet (module fixture); the
project name is the test's own and the fixture removes its containers, network and volumes on every
exit path. Figures (seconds from ``up`` to healthy and to the first formation) are printed.
"""

from __future__ import annotations

import json
import os
import re
import time
import uuid

import pytest

from tests.support import ROOT
from tests.support.docker_fleet import (
    ComposeFleet,
    docker_unavailable,
    fleet_status,
    form_wedge,
    heli_gcs,
    in_formation,
    take_off_and_form,
    wait_for,
)

pytestmark = pytest.mark.docker

COMPOSE = ROOT / "docker" / "compose.yaml"
FOLLOWERS = [1, 2, 3, 4]
SERVICES = {"gcs", "router", "world", "leader", "fcs1", "fcs2", "fcs3", "fcs4"}
TOLERANCE_M = 0.5
FIGURES: dict[str, float] = {}


def _require_docker() -> None:
    reason = docker_unavailable(need_compose=True)
    if reason is not None:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the container tests: {reason}")
        pytest.skip(reason)


def _up(deployment: ComposeFleet) -> float:
    """``up -d``; return the wall s until every service is healthy."""
    start = time.monotonic()
    deployment.compose("up", "-d", "--no-build")
    healthy = wait_for(lambda: deployment.healthy() == SERVICES, 180.0)
    assert healthy, f"healthy: {sorted(deployment.healthy())}"
    return time.monotonic() - start


@pytest.fixture(scope="module")
def fleet():
    _require_docker()
    with ComposeFleet(COMPOSE, f"hfdock{uuid.uuid4().hex[:6]}") as deployment:
        FIGURES["up_to_healthy_s"] = _up(deployment)
        deployment.started = time.monotonic() - FIGURES["up_to_healthy_s"]
        yield deployment
    assert not deployment.containers(), "down --volumes left containers"


def test_a_ground_station_on_the_host_arms_takes_off_and_forms_the_wedge_through_udp_14550(fleet) -> None:
    run = heli_gcs("param", "set", "TKO_SPEED", "2.5", "--all")  # read back after down and up (the params volume)
    assert run.returncode == 0 and run.stdout.count("ACCEPTED") == 4, run.stdout + run.stderr
    assert heli_gcs("param", "get", "TKO_SPEED", "--all").stdout.count("TKO_SPEED = 2.5") == 4
    rows = fleet_status()
    assert [r["id"] for r in rows if r["kind"] == "follower"] == FOLLOWERS
    assert all(r["mode"] == "STANDBY" and not r["armed"] for r in rows if r["kind"] == "follower")
    take_off_and_form(FOLLOWERS)
    formed = form_wedge()
    FIGURES["up_to_formation_s"] = time.monotonic() - fleet.started
    slots = [r["slot_ned_m"][:2] for r in formed]
    assert slots == [[-4.0, -4.0], [-4.0, 4.0], [-8.0, -8.0], [-8.0, 8.0]]  # the wedge behind the leader
    print(f"\ndocker fleet: up to all 8 healthy {FIGURES['up_to_healthy_s']:.1f} s, "
          f"up to the wedge formed {FIGURES['up_to_formation_s']:.1f} s")


def test_a_crashed_flight_controller_is_restarted_by_its_policy_and_rejoins_the_formation(fleet) -> None:
    # vehicle 4 is a leaf of the idle tree (it hears 2; nobody hears it): the others fly on. Docker
    # restarts the container within a second, inside the world's step timeout: the world names the
    # lost connection and takes the new controller on the same link ("up again") without a drop.
    fleet.crash("fcs4")
    back = wait_for(lambda: fleet.inspect("fcs4")["RestartCount"] == 1 and "fcs4" in fleet.healthy(), 90.0)
    assert back, fleet.inspect("fcs4")["State"]
    world = fleet.logs("world")
    lost = re.search(r"vehicle 4: controller (connection lost|disconnected)", world)
    assert lost and "vehicle 4: controller up again" in world[lost.end():], world[-2000:]
    assert "vehicle 4 dropped" not in world
    assert in_formation([1, 2, 3], TOLERANCE_M), fleet_status()
    row = {r["id"]: r for r in fleet_status()}[4]
    assert (row["mode"], row["armed"]) == ("STANDBY", False)  # a restarted heli-fcs starts disarmed
    assert heli_gcs("param", "get", "TKO_SPEED", "--id", "4").stdout.count("TKO_SPEED = 2.5") == 1  # params volume
    landed = wait_for(lambda: {r["id"]: r for r in fleet_status()}[4]["position_ned_m"][2] > -0.1, 30.0)
    assert landed, fleet_status()  # disarmed in the air, its helicopter fell
    take_off_and_form([4])
    # a restarted controller has the fleet file's formation, not the one sent at run time: send it again
    form_wedge()


def test_a_flight_controller_killed_through_compose_stays_down_and_the_others_hold_their_slots(fleet) -> None:
    # Docker restarts no container it was told to stop or kill; `docker-compose start` brings it back
    fleet.compose("kill", "fcs3")
    assert wait_for(lambda: fleet.logs("world").count("vehicle 3 dropped") == 1, 20.0, 0.5)
    time.sleep(3.0)
    state = fleet.inspect("fcs3")["State"]
    assert (state["Status"], state["ExitCode"], fleet.inspect("fcs3")["RestartCount"]) == ("exited", 137, 0)
    assert in_formation([1, 2, 4], TOLERANCE_M), fleet_status()
    fleet.compose("start", "fcs3")
    assert wait_for(lambda: "vehicle 3 rejoined" in fleet.logs("world"), 60.0, 0.5), fleet.logs("world")[-2000:]
    assert wait_for(lambda: "fcs3" in fleet.healthy(), 60.0)
    take_off_and_form([3])
    form_wedge()


def test_stop_ends_every_container_cleanly_and_the_tlogs_are_in_the_runs_volume(fleet) -> None:
    fleet.compose("stop", "world")  # first, so that it ends with status 0 rather than "no participant left"
    fleet.compose("stop", "--timeout", "20")
    for service in SERVICES:
        state, log = fleet.inspect(service)["State"], fleet.logs(service)
        assert (state["Status"], state["ExitCode"], state["OOMKilled"]) == ("exited", 0, False), (service, log[-1500:])
        assert "Traceback" not in log, (service, log[-3000:])
    runs = fleet.volume_dir("runs")
    world = json.loads((runs / "world_summary.json").read_text())
    assert world["status"] == "stopped", world
    from pymavlink import mavutil

    for name in ("vehicle_1", "vehicle_2", "vehicle_3", "vehicle_4", "leader_100"):
        log = mavutil.mavlink_connection(str(runs / "tlogs" / f"{name}.tlog"))
        assert log.recv_match(type="HEARTBEAT") is not None, name
    world_log = runs / "tlogs" / "world_250.tlog"  # the world heartbeats to no ground station (sitl/world_gcs.py)
    assert not world_log.exists() or mavutil.mavlink_connection(str(world_log)).recv_match(type="HEARTBEAT") is None
    assert any(path.name.startswith("gcs_") for path in (runs / "tlogs").iterdir())  # what heli-gcs sent


def test_down_leaves_no_container_and_a_parameter_set_before_it_is_there_after_up(fleet) -> None:
    fleet.compose("down", "--timeout", "20")
    assert not fleet.containers()
    FIGURES["second_up_to_healthy_s"] = _up(fleet)
    run = heli_gcs("param", "get", "TKO_SPEED", "--all")
    assert run.returncode == 0 and run.stdout.count("TKO_SPEED = 2.5") == 4, run.stdout + run.stderr
    rows = fleet_status()
    assert all(r["mode"] == "STANDBY" and -r["position_ned_m"][2] < 0.1 for r in rows if r["kind"] == "follower")

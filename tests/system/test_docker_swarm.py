"""The fleet beyond compose: ``docker/stack/stack.yaml`` (``heli-fleet compose --vehicles 4 --stack``)
deployed with ``docker stack deploy`` on a one-node swarm of the test's own, and flown by ``heli-gcs``
on the host through UDP 14550, published in host mode on the hub's node.

The swarm starts every service at once (no ``depends_on``): the fleet must come up whatever the
order. Marked ``docker`` (``python -m pytest -m docker``, a step of ``.ci/run``); skips with the
reason when no engine can run or the engine is already part of a swarm (it is not ours to leave),
and fails instead under CI. The swarm is left (``docker swarm leave --force``) on every exit path.
"""

from __future__ import annotations

import json
import os
import time
import uuid

import pytest

from tests.support import ROOT
from tests.support.docker_fleet import (
    FOLLOWERS,
    SwarmStack,
    docker_unavailable,
    fleet_status,
    form_wedge,
    heli_gcs,
    swarm_state,
    take_off_and_form,
    wait_for,
)

pytestmark = pytest.mark.docker

STACK = ROOT / "docker" / "stack" / "stack.yaml"
SERVICES = {"gcs", "router", "world", "leader", "fcs1", "fcs2", "fcs3", "fcs4"}


def _require_swarm() -> None:
    reason = docker_unavailable(need_compose=False)
    if reason is None and swarm_state() != "inactive":
        reason = f"this engine is already in a swarm ({swarm_state()}): the test makes and leaves one of its own"
    if reason is not None:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the swarm test: {reason}")
        pytest.skip(reason)


FIGURES: dict[str, float] = {}


@pytest.fixture(scope="module")
def stack():
    _require_swarm()
    with SwarmStack(STACK, f"hfswarm{uuid.uuid4().hex[:6]}") as deployed:
        deployed.started = time.monotonic()
        deployed.deploy()
        yield deployed
    assert swarm_state() == "inactive"


def test_the_stack_deploys_on_a_one_node_swarm_and_every_service_becomes_healthy_in_any_start_order(stack) -> None:
    assert wait_for(lambda: stack.healthy() == SERVICES, 240.0), f"healthy: {sorted(stack.healthy())}"
    FIGURES["healthy_s"] = time.monotonic() - stack.started
    print(f"\nswarm stack: deploy to all 8 healthy {FIGURES['healthy_s']:.1f} s")
    world = stack.logs("world")
    assert "Traceback" not in world and "vehicle 4: controller connected" in world, world[-2000:]


def test_a_ground_station_on_the_host_forms_the_wedge_through_the_stacks_hub(stack) -> None:
    run = heli_gcs("--wait", "10", "status", "--once", "--json")
    assert run.returncode == 0, run.stderr
    rows = json.loads(run.stdout)
    assert [r["id"] for r in rows if r["kind"] == "follower"] == FOLLOWERS
    assert [r["id"] for r in rows if r["kind"] == "leader"] == [100]
    take_off_and_form(FOLLOWERS)
    formed = form_wedge()
    print(f"\nswarm stack: deploy to the wedge formed {time.monotonic() - stack.started:.1f} s")
    assert [r["slot_ned_m"][:2] for r in formed] == [[-4.0, -4.0], [-4.0, 4.0], [-8.0, -8.0], [-8.0, 8.0]]
    runs = stack.volume_dir("runs")
    assert {f"vehicle_{i}.tlog" for i in FOLLOWERS} <= {p.name for p in (runs / "tlogs").iterdir()}
    assert all(r["armed"] for r in fleet_status() if r["kind"] == "follower")

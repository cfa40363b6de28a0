"""The docker deployment without Docker: the compose file is what ``heli-fleet compose`` writes,
``docker-compose config`` accepts it, and its services, run as hosts in network namespaces with
their commands, environment, volumes, ports and start order, make a fleet that flies."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
import yaml

from gcs_tools.fleet.compose import compose_document, render_yaml, stack_document
from tests.support import ROOT
from tests.support.netns_compose import HOST_ADDRESS, NetnsDeployment, dockerfile_healthcheck, start_order

DOCKER = ROOT / "docker"
GENERATED = ("compose.yaml", "fleet/fleet.toml", "fleet/idle4.toml")


def test_the_checked_in_compose_file_and_its_fleet_folder_are_what_heli_fleet_compose_writes(run_cli, tmp_path) -> None:
    result = run_cli("gcs_tools.cli.fleet", "compose", "--vehicles", "4", "--out", str(tmp_path / "compose.yaml"),
                     "--build-context", "..")
    assert result.returncode == 0, result.stderr
    for name in GENERATED:
        assert (tmp_path / name).read_bytes() == (DOCKER / name).read_bytes(), (
            f"docker/{name} is stale: heli-fleet compose --vehicles 4 --out docker/compose.yaml")


def test_the_checked_in_stack_file_and_its_fleet_folder_are_what_heli_fleet_compose_stack_writes(run_cli,
                                                                                                   tmp_path) -> None:
    result = run_cli("gcs_tools.cli.fleet", "compose", "--vehicles", "4", "--stack", "--out",
                     str(tmp_path / "stack.yaml"))
    assert result.returncode == 0, result.stderr
    for name in ("stack.yaml", "fleet/fleet.toml", "fleet/idle4.toml"):
        assert (tmp_path / name).read_bytes() == (DOCKER / "stack" / name).read_bytes(), (
            f"docker/stack/{name} is stale: heli-fleet compose --vehicles 4 --stack --out docker/stack/stack.yaml")


def test_the_stack_file_has_what_a_swarm_reads_and_nothing_it_ignores() -> None:
    document = stack_document(4)
    assert yaml.safe_load(render_yaml(document)) == document
    services = yaml.safe_load((DOCKER / "stack" / "stack.yaml").read_text())["services"]
    assert set(services) == {"gcs", "router", "world", "leader", "fcs1", "fcs2", "fcs3", "fcs4"}
    for name, service in services.items():
        assert not {"build", "depends_on", "restart"} & set(service), name  # swarm ignores them
        assert service["networks"] == ["fleet"] and service["deploy"]["endpoint_mode"] == "dnsrr"
        assert service["deploy"]["restart_policy"]["condition"] == "any"
        assert [c["target"] for c in service["configs"]] == ["/etc/heliform/fleet.toml", "/etc/heliform/idle4.toml"]
        assert not any(v.startswith("./") for v in service.get("volumes", []))  # no bind mount: configs
        label = "ground" if name == "gcs" else "vehicles"
        assert service["deploy"]["placement"]["constraints"] == [f"node.labels.heliform.{label} == true"]
    assert services["gcs"]["ports"] == [{"target": 14550, "published": 14550, "protocol": "udp", "mode": "host"}]
    assert document["networks"] == {"fleet": {"driver": "overlay", "attachable": True}}


def test_heli_fleet_compose_refuses_stack_with_secure_by_saying_why(run_cli, tmp_path) -> None:
    result = run_cli("gcs_tools.cli.fleet", "compose", "--vehicles", "2", "--stack", "--secure", "--out",
                     str(tmp_path / "s.yaml"))
    assert result.returncode == 2
    assert "--stack and --secure together are not supported" in result.stderr
    assert not (tmp_path / "s.yaml").exists()


def test_the_emitted_yaml_means_the_document_it_was_built_from() -> None:
    for n in (1, 4, 13):
        document = compose_document(n)
        assert yaml.safe_load(render_yaml(document, "a header\n\nline")) == document
    services = yaml.safe_load((DOCKER / "compose.yaml").read_text())["services"]
    assert list(services) == ["gcs", "router", "world", "leader", "fcs1", "fcs2", "fcs3", "fcs4"]
    assert start_order(services)[:3] == ["gcs", "router", "world"]
    assert all("network_mode" not in s for s in services.values())
    assert services["gcs"]["ports"] == ["14550:14550/udp"]


def test_heli_fleet_compose_refuses_a_fleet_size_out_of_range_with_a_clear_error(run_cli, tmp_path) -> None:
    result = run_cli("gcs_tools.cli.fleet", "compose", "--vehicles", "0", "--out", str(tmp_path / "c.yaml"))
    assert result.returncode == 2
    assert result.stderr.splitlines()[-1] == "heli-fleet compose: error: argument --vehicles: 0: must be 1..64"
    assert not (tmp_path / "c.yaml").exists()


def test_heli_fleet_compose_realtime_writes_a_realtime_fleet_file(run_cli, tmp_path) -> None:
    from heliform.fleet import load_fleet

    result = run_cli("gcs_tools.cli.fleet", "compose", "--vehicles", "2", "--realtime", "--out",
                     str(tmp_path / "c.yaml"), "--build-context", "none")
    assert result.returncode == 0, result.stderr
    fleet = load_fleet(tmp_path / "fleet" / "fleet.toml")
    assert (fleet.clock, fleet.n, fleet.world_host, fleet.world_listen_host) == ("realtime", 2, "world", "0.0.0.0")
    assert fleet.zenoh_connect == ("tcp/router:7447",) and fleet.gcs_addresses == (("gcs", 14550),)
    document = yaml.safe_load((tmp_path / "c.yaml").read_text())
    assert "build" not in document["services"]["gcs"] and set(document["services"]) >= {"fcs1", "fcs2"}


def test_docker_compose_config_accepts_the_checked_in_compose_file() -> None:
    binary = shutil.which("docker-compose")
    if binary is None:
        if os.environ.get("CI"):
            pytest.fail("docker-compose is missing in CI (.ci/run installs Debian's docker-compose)")
        pytest.skip("docker-compose not installed (apt-get install -y docker-compose)")
    result = subprocess.run([binary, "-f", str(DOCKER / "compose.yaml"), "config"], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    resolved = yaml.safe_load(result.stdout)
    assert set(resolved["services"]) == {"gcs", "router", "world", "leader", "fcs1", "fcs2", "fcs3", "fcs4"}
    assert resolved["services"]["world"]["depends_on"]["router"]["condition"] == "service_healthy"
    assert str(DOCKER / "fleet") + ":/etc/heliform:ro" in resolved["services"]["fcs1"]["volumes"]
    assert resolved["services"]["fcs1"]["restart"] == "unless-stopped"
    stack = subprocess.run([binary, "-f", str(DOCKER / "stack" / "stack.yaml"), "config"], capture_output=True,
                           text=True, timeout=60)
    assert stack.returncode == 0, stack.stderr
    assert yaml.safe_load(stack.stdout)["configs"]["fleet"]["file"] == str(DOCKER / "stack" / "fleet" / "fleet.toml")


def test_the_dockerfile_runs_as_a_non_root_user_with_the_health_probe_and_copies_what_exists() -> None:
    text = (DOCKER / "Dockerfile").read_text()
    lines = [line.split() for line in text.splitlines() if line and not line.startswith("#")]
    users = [words[1] for words in lines if words[0] == "USER"]
    assert users and users[-1] not in ("root", "0")
    assert dockerfile_healthcheck(DOCKER / "Dockerfile") == ["python", "-m", "gcs_tools.fleet.health"]
    ignored = {line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()}
    for words in lines:
        if words[0] == "COPY" and not words[1].startswith("--from="):  # --from: a build stage, not the context
            for source in words[1:-1]:
                # a glob may match nothing (docker/wheelhous[e]: the optional wheelhouse), a plain path must exist
                assert "[" in source or (ROOT / source).exists(), source
                assert source not in ignored, f"{source} is copied but .dockerignore excludes it"
    assert "docker/wheelhouse" not in ignored and "docker/wheelhouse/" in (ROOT / ".gitignore").read_text()


def _netns_available() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 (ip) is not installed"
    probe = f"hfprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    subprocess.run(["ip", "netns", "delete", probe], capture_output=True)
    return None if made.returncode == 0 else f"cannot create a network namespace: {made.stderr.strip()}"


@pytest.mark.slow
def test_the_compose_services_as_hosts_in_network_namespaces_fly_for_a_ground_station_on_the_host(tmp_path) -> None:
    reason = _netns_available()
    if reason is not None:
        pytest.skip(reason)
    tag = f"hf{uuid.uuid4().hex[:5]}"
    with NetnsDeployment(DOCKER / "compose.yaml", DOCKER / "Dockerfile", tmp_path, tag) as deployment:
        deployment.up(health_timeout_s=120.0)
        published = deployment.services["gcs"]["ports"][0].split(":")[1].split("/")[0]
        gcs = f"{deployment.addresses['gcs']}:{published}"
        result = deployment.host_run([sys.executable, "-m", "tests.support.remote_gcs", "--hub", gcs, "--followers",
                                      "1,2,3,4", "--altitude", "3", "--timeout", "120"], timeout_s=180)
        for name in ("fcs1", "fcs2", "fcs3", "fcs4", "leader", "world"):
            assert deployment.processes[name].poll() is None, f"{name} died: {deployment.logs[name].read_text()}"
        codes = deployment.down()
    logs = {name: path.read_text(errors="replace")[-2000:] for name, path in deployment.logs.items()}
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}\n{json.dumps(logs, indent=1)}"
    flight = json.loads(result.stdout)
    assert {k: v["type"] for k, v in flight["heartbeats"].items() if k in "1234"} == dict.fromkeys("1234", 4)
    assert all(flight["acks"][f"{s}/{c}"] == 0 for s in range(1, 5) for c in (400, 22))
    assert all(flight["z"][str(s)] < -2.4 for s in range(1, 5))
    assert HOST_ADDRESS.startswith("198.18.")
    # SIGTERM in reverse dependency order, as `docker compose down` sends it: every service exits 0,
    # except that the world, whose controllers went first, reports that nobody is left
    world = json.loads((tmp_path / "volumes" / "runs" / "world_summary.json").read_text())
    assert {k: v for k, v in codes.items() if k != "world"} == dict.fromkeys(set(codes) - {"world"}, 0), (codes, logs)
    assert (codes["world"], world["status"]) == (0, "stopped") or (
        codes["world"] == 1 and world["reason"].startswith("no participant left")), (codes, world["reason"])
    # the hub recorded every system's telemetry in the runs volume; the world sends ground stations only its
    # CRITICAL announcements, never a HEARTBEAT (it is no vehicle: sitl/world_gcs.py)
    tlogs = tmp_path / "volumes" / "runs" / "tlogs"
    from pymavlink import mavutil

    for name in ("vehicle_1", "vehicle_4", "leader_100", "gcs_255"):
        log = mavutil.mavlink_connection(str(tlogs / f"{name}.tlog"))
        assert log.recv_match(type="HEARTBEAT") is not None, name
    world_log = tlogs / "world_250.tlog"
    assert not world_log.exists() or mavutil.mavlink_connection(str(world_log)).recv_match(type="HEARTBEAT") is None
    assert not list(Path("/etc/netns").glob(f"{tag}-*")) and tag not in subprocess.run(
        ["ip", "netns", "list"], capture_output=True, text=True).stdout

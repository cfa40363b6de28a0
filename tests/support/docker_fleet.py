"""The compose fleet on a real Docker engine, for tests: ``docker-compose`` (v1, Debian's) with a
project name of the test's own, its containers, their logs and volumes, and ``heli-gcs`` on the
host reaching the fleet through the published UDP port.

Nothing here is a test. :func:`docker_unavailable` says why the engine cannot run (None when it can);
:class:`ComposeFleet` always removes what it made (containers, network, volumes) when its block ends.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from heliform.mavlink import heliform_dialect as mavlink
from tests.support import ROOT

IMAGE = "heliform:latest"
GCS_PORT = 14550
FOLLOWERS = [1, 2, 3, 4]
BUILD_HINT = "docker/build-offline.sh (air-gapped) or docker build -f docker/Dockerfile -t heliform . (online)"


def docker_unavailable(need_compose: bool = True) -> str | None:
    """Why the container tests cannot run here (None: they can): a missing client, a daemon that does
    not answer, the image not built, or the published GCS port taken on this host."""
    if shutil.which("docker") is None:
        return "no docker client (apt-get install -y docker.io)"
    if need_compose and shutil.which("docker-compose") is None:
        return "no docker-compose (apt-get install -y docker-compose)"
    info = subprocess.run(["docker", "info", "--format", "{{.ServerVersion}}"], capture_output=True, text=True,
                          timeout=30)
    if info.returncode != 0:
        return f"the Docker engine does not answer ({info.stderr.strip()[:200]}); start dockerd as root"
    if subprocess.run(["docker", "image", "inspect", IMAGE], capture_output=True).returncode != 0:
        return f"image {IMAGE} not built: {BUILD_HINT}"
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(("0.0.0.0", GCS_PORT))
    except OSError as exc:
        return f"UDP {GCS_PORT} is taken on this host ({exc.strerror}): the fleet publishes it"
    finally:
        probe.close()
    return None


def heli_gcs(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``heli-gcs --connect udp:127.0.0.1:14550 ARGS``: a ground station on the Docker host."""
    command = [sys.executable, "-m", "gcs_tools.cli.gcs", "--connect", f"udp:127.0.0.1:{GCS_PORT}", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def fleet_status() -> list[dict]:
    """``heli-gcs status --once --json``: one row per vehicle heard ([] when none answers)."""
    run = heli_gcs("status", "--once", "--json")  # exit 3 when a follower is not heard: the others are listed
    return json.loads(run.stdout) if run.returncode in (0, 3) and run.stdout.strip() else []


def wait_for(predicate, timeout_s: float, period_s: float = 1.0):
    """Call ``predicate`` until it returns something truthy (returned) or ``timeout_s`` wall s pass (None)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value or None
        time.sleep(period_s)


def in_formation(ids: list[int], tolerance_m: float) -> list[dict] | None:
    """The status rows when every follower of ``ids`` flies FORMATION within ``tolerance_m`` of its slot."""
    rows = {r["id"]: r for r in fleet_status()}
    ok = all(i in rows and rows[i]["mode"] == "FORMATION" and rows[i]["formation_error_m"] is not None
             and rows[i]["formation_error_m"] < tolerance_m for i in ids)
    return [rows[i] for i in ids] if ok else None


def take_off_and_form(ids: list[int]) -> None:
    """Arm ``ids``, take them off to 5 m, wait until they hover, switch them to FORMATION."""
    for command in (["arm"], ["takeoff", "--alt", "5"]):
        run = heli_gcs(*command, "--ids", ",".join(map(str, ids)))
        assert run.returncode == 0 and run.stdout.count("ACCEPTED") == len(ids), run.stdout + run.stderr

    def hovering() -> bool:
        rows = {r["id"]: r for r in fleet_status()}
        return all(i in rows and rows[i]["mode"] == "HOLD" and -rows[i]["position_ned_m"][2] > 4.8 for i in ids)

    assert wait_for(hovering, 60.0), fleet_status()
    run = heli_gcs("mode", "FORMATION", "--ids", ",".join(map(str, ids)))
    assert run.returncode == 0, run.stdout + run.stderr


def form_wedge(tolerance_m: float = 0.5) -> list[dict]:
    """``heli-gcs formation set --shape wedge`` to all four; return their status rows once every one
    flies that formation within the tolerance of its slot."""
    run = heli_gcs("formation", "set", "--shape", "wedge", "--spacing", "4", "--at", "+1", "--transition", "4")
    accepted = re.search(r"formation (\d+) accepted by all 4 followers", run.stdout)
    assert run.returncode == 0 and accepted, run.stdout + run.stderr
    fid = int(accepted.group(1))

    transition = mavlink.HELIFORM_FORMATION_FLAGS_TRANSITION

    def formed() -> list[dict] | None:  # in force, its 4 s transition over, every follower within tolerance
        rows = in_formation(FOLLOWERS, tolerance_m)
        return rows if rows and all(r["formation_id"] == fid and not (r["formation_flags"] or 0) & transition
                                    for r in rows) else None

    rows = wait_for(formed, 60.0)
    assert rows, json.dumps(fleet_status(), indent=None)
    return rows


def _health(inspected: dict) -> str | None:
    return (inspected["State"].get("Health") or {}).get("Status")


class ComposeFleet:
    """``docker-compose -p PROJECT -f COMPOSE`` with the commands the tests need.

    The block's end runs ``down --volumes`` (whatever happened inside), so a failed test leaves no
    container, network or volume of its project behind.
    """

    def __init__(self, compose_file: Path, project: str) -> None:
        self.compose_file = Path(compose_file)
        self.project = project

    def __enter__(self) -> ComposeFleet:
        return self

    def __exit__(self, *exc) -> None:
        self.compose("down", "--volumes", "--remove-orphans", "--timeout", "20", check=False)

    def compose(self, *args: str, check: bool = True, timeout: float = 300.0) -> subprocess.CompletedProcess:
        env = dict(os.environ, COMPOSE_PROJECT_NAME=self.project)
        run = subprocess.run(["docker-compose", "-p", self.project, "-f", str(self.compose_file), "--no-ansi", *args],
                             capture_output=True, text=True, timeout=timeout, env=env)
        if check and run.returncode != 0:
            raise RuntimeError(f"docker-compose {' '.join(args)}: {run.returncode}\n{run.stdout}\n{run.stderr}")
        return run

    def containers(self, everything: bool = True) -> dict[str, str]:
        """Service name -> container id of this project (stopped ones too when ``everything``)."""
        run = subprocess.run(["docker", "ps", *(["-a"] if everything else []), "--filter",
                              f"label=com.docker.compose.project={self.project}", "--format",
                              '{{.ID}} {{.Label "com.docker.compose.service"}}'],
                             capture_output=True, text=True, check=True)
        return {service: cid for cid, service in (line.split() for line in run.stdout.splitlines())}

    def inspect(self, service: str) -> dict:
        run = subprocess.run(["docker", "inspect", self.containers()[service]], capture_output=True, text=True,
                             check=True)
        return json.loads(run.stdout)[0]

    def healthy(self) -> set[str]:
        """The services whose container reports healthy now."""
        return {s for s in self.containers() if _health(self.inspect(s)) == "healthy"}

    def logs(self, service: str) -> str:
        run = subprocess.run(["docker", "logs", self.containers()[service]], capture_output=True, text=True)
        return run.stdout + run.stderr

    def volume_dir(self, name: str) -> Path:
        """The host folder of the project's named volume ``name`` (root reads it directly)."""
        run = subprocess.run(["docker", "volume", "inspect", "-f", "{{.Mountpoint}}", f"{self.project}_{name}"],
                             capture_output=True, text=True, check=True)
        return Path(run.stdout.strip())

    def crash(self, service: str) -> int:
        """SIGKILL the service's own process (the child of the container's init) from the host, as a
        crash or the kernel's OOM killer would: Docker sees the container die, not a stop it was asked
        for, so the restart policy applies. Return the pid killed."""
        init_pid = self.inspect(service)["State"]["Pid"]
        children = Path(f"/proc/{init_pid}/task/{init_pid}/children").read_text().split()
        pid = int(children[0])
        os.kill(pid, 9)
        return pid


def _docker(*args: str, check: bool = True, timeout: float = 120.0) -> subprocess.CompletedProcess:
    run = subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)
    if check and run.returncode != 0:
        raise RuntimeError(f"docker {' '.join(args)}: {run.returncode}\n{run.stdout}\n{run.stderr}")
    return run


def swarm_state() -> str:
    """This engine's swarm state: ``inactive``, ``active``, ..."""
    return _docker("info", "--format", "{{.Swarm.LocalNodeState}}").stdout.strip()


class SwarmStack:
    """A one-node swarm of its own (``docker swarm init`` on loopback) and one stack deployed on it.

    The node gets both placement labels (``heliform.vehicles``, ``heliform.ground``), so every
    service of ``heli-fleet compose --stack`` can run on it. The block's end removes the stack,
    waits for its containers to be gone, removes its volumes and leaves the swarm
    (``docker swarm leave --force``), whatever happened inside.
    """

    def __init__(self, stack_file: Path, name: str) -> None:
        self.stack_file = Path(stack_file)
        self.name = name

    def __enter__(self) -> SwarmStack:
        _docker("swarm", "init", "--advertise-addr", "127.0.0.1", "--listen-addr", "127.0.0.1:2377")
        try:
            node = _docker("info", "--format", "{{.Swarm.NodeID}}").stdout.strip()
            _docker("node", "update", "--label-add", "heliform.vehicles=true", "--label-add", "heliform.ground=true",
                    node)
        except Exception:
            _docker("swarm", "leave", "--force", check=False)
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            _docker("stack", "rm", self.name, check=False)
            wait_for(lambda: not _docker("ps", "-aq", "--filter", f"label=com.docker.stack.namespace={self.name}",
                                         check=False).stdout.split(), 60.0)  # removed, not only stopped
            for volume in _docker("volume", "ls", "-q", "--filter", f"label=com.docker.stack.namespace={self.name}",
                                  check=False).stdout.split():
                _docker("volume", "rm", volume, check=False)
        finally:
            _docker("swarm", "leave", "--force", check=False)
            _docker("network", "rm", "docker_gwbridge", check=False)  # made by swarm init

    def deploy(self) -> None:
        """``docker stack deploy -c STACK NAME`` from the stack file's folder (its configs are relative)."""
        run = subprocess.run(["docker", "stack", "deploy", "-c", self.stack_file.name, self.name],
                             capture_output=True, text=True, timeout=120, cwd=self.stack_file.parent)
        if run.returncode != 0:
            raise RuntimeError(f"docker stack deploy: {run.returncode}\n{run.stdout}\n{run.stderr}")

    def containers(self) -> dict[str, str]:
        """Service name (without the stack's prefix) -> id of its running container."""
        run = _docker("ps", "--filter", f"label=com.docker.stack.namespace={self.name}", "--format",
                      '{{.ID}} {{.Label "com.docker.swarm.service.name"}}', check=False)
        prefix = f"{self.name}_"
        pairs = (line.split() for line in run.stdout.splitlines())
        return {service.removeprefix(prefix): cid for cid, service in pairs}

    def healthy(self) -> set[str]:
        """The services whose container reports healthy now."""
        inspected = {}
        for service, cid in self.containers().items():
            run = _docker("inspect", cid, check=False)
            if run.returncode == 0:
                inspected[service] = json.loads(run.stdout)[0]
        return {s for s, info in inspected.items() if _health(info) == "healthy"}

    def logs(self, service: str) -> str:
        run = _docker("service", "logs", "--raw", f"{self.name}_{service}", check=False)
        return run.stdout + run.stderr

    def volume_dir(self, name: str) -> Path:
        run = _docker("volume", "inspect", "-f", "{{.Mountpoint}}", f"{self.name}_{name}")
        return Path(run.stdout.strip())

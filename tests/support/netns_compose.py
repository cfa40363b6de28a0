"""Run a compose file without Docker: every service as its own host in its own network namespace.

What stands in for what:

- the project network (a bridge): a namespace ``<tag>-net`` holding a bridge; the "Docker
  host" sits on it at 198.18.0.1;
- a container: a namespace ``<tag>-<service>`` with ``lo`` and ``eth0`` (a veth into the
  bridge), 198.18.0.(10 + k)/24;
- service-name DNS: ``/etc/netns/<namespace>/hosts`` naming every service, which
  ``ip netns exec`` bind-mounts on ``/etc/hosts``;
- ``command``, ``environment``: the same argv and variables (on top of this environment, with
  this venv first on ``PATH``);
- ``volumes``: bind mounts and named volumes become folders; their container paths are
  rewritten in argv and environment;
- ``depends_on: condition: service_healthy``: the service's health test (its
  ``healthcheck.test``, else the Dockerfile's ``HEALTHCHECK CMD``) run in its namespace until
  it passes;
- ``ports`` (published): the host reaches the container port at the service's address over the
  bridge.

Addresses are in 198.18.0.0/15 (RFC 2544 benchmarking), so nothing leaves the namespaces. Needs
root and ``ip`` (iproute2). :meth:`NetnsDeployment.down` stops every process group it started
(in reverse dependency order, as ``docker compose down``) and deletes every namespace, link and
hosts file; it runs on every exit path of the context manager.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

HOST_ADDRESS = "198.18.0.1"
NETNS_ETC = Path("/etc/netns")


def start_order(services: dict) -> list[str]:
    """Service names so that each comes after everything it depends on (file order otherwise)."""
    order: list[str] = []
    visiting: set[str] = set()

    def visit(name: str) -> None:
        if name in order:
            return
        if name in visiting:
            raise ValueError(f"depends_on cycle through {name}")
        visiting.add(name)
        for dep in _depends(services[name]):
            if dep not in services:
                raise ValueError(f"{name} depends on unknown service {dep}")
            visit(dep)
        visiting.discard(name)
        order.append(name)

    for name in services:
        visit(name)
    return order


def _depends(service: dict) -> dict[str, str]:
    deps = service.get("depends_on") or {}
    if isinstance(deps, list):
        return {d: "service_started" for d in deps}
    return {d: (spec or {}).get("condition", "service_started") for d, spec in deps.items()}


def dockerfile_healthcheck(dockerfile: Path) -> list[str]:
    """The exec-form argv of the Dockerfile's ``HEALTHCHECK ... CMD [...]``."""
    match = re.search(r"^HEALTHCHECK\b.*?\bCMD\s+(\[.*\])\s*$", dockerfile.read_text(), re.MULTILINE)
    if match is None:
        raise ValueError(f"{dockerfile}: no exec-form HEALTHCHECK CMD")
    return json.loads(match.group(1))


class NetnsDeployment:
    """The services of a compose file as processes in network namespaces (a context manager).

    Parameters
    ----------
    compose_path : Path
        The compose file.
    dockerfile : Path
        The image's Dockerfile (its HEALTHCHECK is the default health test).
    work_dir : Path
        Where named volumes, working directories and logs go.
    tag : str
        Prefix of every namespace and link name (short: interface names have 15 characters).
    """

    def __init__(self, compose_path: Path, dockerfile: Path, work_dir: Path, tag: str) -> None:
        self.compose_path = compose_path
        self.document = yaml.safe_load(compose_path.read_text())
        self.services: dict = self.document["services"]
        self.order = start_order(self.services)
        self.default_health = dockerfile_healthcheck(dockerfile)
        self.work_dir = work_dir
        self.tag = tag
        self.net = f"{tag}-net"
        self.addresses = {name: f"198.18.0.{10 + k}" for k, name in enumerate(self.services)}
        self.processes: dict[str, subprocess.Popen] = {}
        self.namespaces: list[str] = []
        self.logs: dict[str, Path] = {}
        self.health_s: dict[str, float] = {}

    # -- network -------------------------------------------------------------------------
    def namespace(self, service: str) -> str:
        return f"{self.tag}-{service}"

    @staticmethod
    def _ip(*args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)

    def _add_namespace(self, name: str) -> None:
        self._ip("netns", "add", name)
        self.namespaces.append(name)
        self._ip("-n", name, "link", "set", "lo", "up")

    def network_up(self) -> None:
        """The bridge (with the host on it) and one connected namespace per service."""
        self._add_namespace(self.net)
        self._ip("-n", self.net, "link", "add", "br0", "type", "bridge")
        self._ip("-n", self.net, "addr", "add", f"{HOST_ADDRESS}/24", "dev", "br0")
        self._ip("-n", self.net, "link", "set", "br0", "up")
        hosts = "127.0.0.1 localhost\n" + "".join(f"{a} {s}\n" for s, a in self.addresses.items())
        for k, service in enumerate(self.services):
            ns = self.namespace(service)
            self._add_namespace(ns)
            folder = NETNS_ETC / ns
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "hosts").write_text(hosts)
            veth = f"v{k}"
            self._ip("-n", self.net, "link", "add", veth, "type", "veth", "peer", "name", "eth0", "netns", ns)
            self._ip("-n", self.net, "link", "set", veth, "master", "br0")
            self._ip("-n", self.net, "link", "set", veth, "up")
            self._ip("-n", ns, "addr", "add", f"{self.addresses[service]}/24", "dev", "eth0")
            self._ip("-n", ns, "link", "set", "eth0", "up")

    # -- processes -----------------------------------------------------------------------
    def _mounts(self, service: str) -> list[tuple[str, str]]:
        """(container path, host folder) of a service's volumes, longest container path first."""
        mounts = []
        for spec in self.services[service].get("volumes", []):
            source, target = spec.split(":")[:2]
            if source.startswith((".", "/")):
                host = (self.compose_path.parent / source).resolve()
            else:
                host = self.work_dir / "volumes" / source
                host.mkdir(parents=True, exist_ok=True)
            mounts.append((target, str(host)))
        return sorted(mounts, key=lambda m: -len(m[0]))

    def _rewrite(self, service: str, text: str) -> str:
        for target, host in self._mounts(service):
            if text == target or text.startswith(target + "/"):
                return host + text[len(target):]
        return text

    def _argv(self, service: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.namespace(service), *(self._rewrite(service, a) for a in argv)]

    def _env(self, service: str) -> dict[str, str]:
        env = dict(os.environ)
        env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
        env["PYTHONUNBUFFERED"] = "1"
        environment = self.services[service].get("environment") or {}
        if isinstance(environment, list):
            environment = dict(item.split("=", 1) for item in environment)
        env.update({k: self._rewrite(service, str(v)) for k, v in environment.items()})
        return env

    def start(self, service: str) -> None:
        command = self.services[service]["command"]
        home = self.work_dir / "home" / service
        home.mkdir(parents=True, exist_ok=True)
        log = self.work_dir / f"{service}.log"
        self.logs[service] = log
        with open(log, "wb") as out:
            self.processes[service] = subprocess.Popen(self._argv(service, command), env=self._env(service), cwd=home,
                                                       stdout=out, stderr=subprocess.STDOUT, start_new_session=True)

    def healthy(self, service: str) -> subprocess.CompletedProcess:
        """Run the service's health test once in its namespace."""
        test = (self.services[service].get("healthcheck") or {}).get("test") or ["CMD", *self.default_health]
        argv = test[1:] if test[0] in ("CMD", "CMD-SHELL") else test
        if test[0] == "CMD-SHELL":
            argv = ["sh", "-c", " ".join(argv)]
        return subprocess.run(self._argv(service, argv), env=self._env(service), capture_output=True, text=True,
                              timeout=60)

    def wait_healthy(self, service: str, timeout_s: float) -> None:
        start = time.monotonic()
        last = None
        while time.monotonic() - start < timeout_s:
            if self.processes[service].poll() is not None:
                raise RuntimeError(f"{service} exited ({self.processes[service].returncode}); "
                                   f"log:\n{self.logs[service].read_text()[-3000:]}")
            last = self.healthy(service)
            if last.returncode == 0:
                self.health_s[service] = time.monotonic() - start
                return
            time.sleep(0.5)
        raise RuntimeError(f"{service} not healthy within {timeout_s} s: {last.stdout if last else ''}")

    def up(self, health_timeout_s: float = 120.0) -> None:
        """Network, then every service in start order, each once its dependencies are ready."""
        self.network_up()
        for service in self.order:
            for dep, condition in _depends(self.services[service]).items():
                if condition == "service_healthy" and dep not in self.health_s:
                    self.wait_healthy(dep, health_timeout_s)
            self.start(service)

    def host_run(self, argv: list[str], timeout_s: float) -> subprocess.CompletedProcess:
        """Run ``argv`` on the "Docker host" (the bridge's namespace)."""
        env = dict(os.environ)
        env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
        return subprocess.run(["ip", "netns", "exec", self.net, *argv], env=env, capture_output=True, text=True,
                              timeout=timeout_s)

    def _depth(self, service: str) -> int:
        deps = _depends(self.services[service])
        return 1 + max((self._depth(d) for d in deps), default=0)

    def down(self, grace_s: float = 20.0) -> dict[str, int | None]:
        """Stop the services as ``docker compose down`` does: dependents before what they depend
        on, each level in parallel, SIGTERM then SIGKILL after ``grace_s``; then delete the
        namespaces and hosts files. Returns the exit codes."""
        levels = sorted({self._depth(name) for name in self.processes}, reverse=True)
        for level in levels:
            batch = [p for name, p in self.processes.items() if self._depth(name) == level]
            for process in batch:
                if process.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(process.pid, signal.SIGTERM)
            end = time.monotonic() + grace_s
            for process in batch:
                try:
                    process.wait(max(0.1, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(process.pid, signal.SIGKILL)
                    process.wait(5.0)
        for ns in reversed(self.namespaces):
            subprocess.run(["ip", "netns", "delete", ns], capture_output=True, timeout=10)
            shutil.rmtree(NETNS_ETC / ns, ignore_errors=True)
        self.namespaces.clear()
        return {name: p.returncode for name, p in self.processes.items()}

    def __enter__(self) -> NetnsDeployment:
        return self

    def __exit__(self, *exc: object) -> None:
        self.down()

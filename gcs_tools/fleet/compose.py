"""``heli-fleet compose``: a fleet as a docker compose deployment, one container per process.

Services (one image for every role, ``docker/Dockerfile``):

- ``gcs``: the ground-station hub (:mod:`gcs_tools.fleet.hub`), which records a ``.tlog`` per system
  and relays to ground stations; reached as ``gcs``, UDP 14550, published on the host;
- ``router``: the Zenoh router (:mod:`gcs_tools.fleet.router`; the official ``eclipse/zenoh`` image
  can take its place), reached as ``tcp/router:7447``;
- ``world``: ``heli-sitl serve --start ground``, reached as ``world``, TCP 4560 + id - 1;
- ``leader``: ``heli-fcs --leader``;
- ``fcs1`` .. ``fcsN``: ``heli-fcs --id I``.

The fleet is an idle one (as ``heli-fleet up --vehicles N``): on the ground, disarmed, lockstep
at 1x real time (``--realtime``: paced by the wall clock), waiting for a ground station. The
fleet file and its scenario are generated next to the compose file, in ``fleet/``, and mounted
read-only at ``/etc/heliform`` in every container (one file for all, so nothing is repeated per
service). Service names are the hosts: the world binds ``0.0.0.0`` and the controllers reach it
as ``world``, everybody connects to ``tcp/router:7447``, and every node streams to ``gcs:14550``.
Every service restarts when its process dies (``restart: unless-stopped``). Start order:
``gcs`` and ``router`` first; ``world`` once both are healthy; the leader and the
followers once the world is healthy (:mod:`gcs_tools.fleet.health` is each container's probe).

``--stack``: the same fleet for ``docker stack deploy`` on a swarm (:func:`stack_document`): an
overlay network, the fleet folder as swarm configs (every node gets them, no bind mount), no
``depends_on`` (swarm ignores it: every service tolerates any start order, and a process that
ends early is started again by ``deploy.restart_policy``), names resolved to the tasks
themselves (``endpoint_mode: dnsrr``, as on a compose network), the GCS port published on the
node that runs the hub (``mode: host``), and placement by node label: ``heliform.vehicles``
for the world, the router, the leader and the followers; ``heliform.ground`` for the hub.

``--secure``: the Zenoh traffic is authenticated, access-controlled and over TLS
(``docs/security.md``): ``fleet/zenoh-secure`` holds the credentials, the CA and the router's
certificate (for the host name ``router``), every endpoint is ``tls/``. Its files are mode 0600
and the image runs as user ``heli`` (uid 10001): ``chown -R 10001:10001 fleet/zenoh-secure``
before ``docker compose up``.

The document is built as data (:func:`compose_document`) and written as YAML by a small,
deterministic emitter (no YAML library at run time), so the checked-in ``docker/compose.yaml``
regenerates byte for byte.
"""

from __future__ import annotations

import json
from pathlib import Path

from gcs_tools.fleet.launcher import Wiring, write_fleet_file

__all__ = ["CONFIG_DIR", "DATA_DIR", "compose_document", "render_yaml", "stack_document", "write_compose"]

CONFIG_DIR = "/etc/heliform"  # the generated fleet/ folder, mounted read-only
DATA_DIR = "/var/lib/heliform"  # named volumes: params (per-vehicle parameters) and runs (records)
FLEET_FILE = f"{CONFIG_DIR}/fleet.toml"
GCS_PORT = 14550
ZENOH_PORT = 7447
IMAGE = "heliform:latest"
WIRING = Wiring(world_host="world", world_listen_host="0.0.0.0", router_host="router", router_listen_host="0.0.0.0",
                gcs_host="gcs", gcs_bind_host="0.0.0.0")
HEALTHCHECK = {"interval": "5s", "timeout": "10s", "retries": 3, "start_period": "120s"}
MAX_VEHICLES = 64
RESTART = "unless-stopped"
"""A process that dies (a crash, an OOM kill) is started again and rejoins (docs/reliability.md);
one that the operator stopped (``docker compose stop`` or ``kill``) stays stopped, as Docker
treats a container stopped through its API."""


def _service(role: str, command: list[str], volumes: list[str], depends_on: dict | None = None,
             system_id: int | None = None, build: dict | None = None) -> dict:
    environment = {"HELIFORM_ROLE": role, "HELIFORM_FLEET": FLEET_FILE}
    if system_id is not None:
        environment["HELIFORM_ID"] = str(system_id)
    service: dict = {"image": IMAGE}
    if build is not None:
        service["build"] = build
    service.update({"init": True, "restart": RESTART, "command": command, "environment": environment,
                    "volumes": volumes, "healthcheck": dict(HEALTHCHECK)})
    if depends_on:
        service["depends_on"] = {name: {"condition": "service_healthy"} for name in depends_on}
    return service


def compose_document(vehicles: int, build_context: str | None = "..") -> dict:
    """The compose file of a fleet of ``vehicles`` followers, as data.

    Parameters
    ----------
    vehicles : int
        Followers, 1..64 (system ids 1..N; the leader is 100).
    build_context : str or None
        Folder of the repository relative to the compose file, for ``build:`` (None: image only).
    """
    if not 1 <= vehicles <= MAX_VEHICLES:
        raise ValueError(f"--vehicles {vehicles}: 1..{MAX_VEHICLES} followers")
    config = f"./fleet:{CONFIG_DIR}:ro"
    runs = f"runs:{DATA_DIR}/runs"
    build = None if build_context is None else {"context": build_context, "dockerfile": "docker/Dockerfile"}
    services = {
        "gcs": _service("gcs", ["python", "-m", "gcs_tools.fleet.hub", "--listen", f"udp:0.0.0.0:{GCS_PORT}",
                                "--out", f"{DATA_DIR}/runs/tlogs", "--fleet", FLEET_FILE], [config, runs],
                        build=build),
        "router": _service("router", ["python", "-m", "gcs_tools.fleet.router", "--fleet", FLEET_FILE], [config]),
        "world": _service("world", ["heli-sitl", "serve", "--config", FLEET_FILE, "--start", "ground",
                                    "--connect-timeout", "300", "--summary", f"{DATA_DIR}/runs/world_summary.json"],
                          [config, runs], depends_on=["gcs", "router"]),
        "leader": _service("leader", ["heli-fcs", "--config", FLEET_FILE, "--leader"], [config],
                           depends_on=["router", "world"]),
    }
    services["gcs"]["ports"] = [f"{GCS_PORT}:{GCS_PORT}/udp"]
    for i in range(1, vehicles + 1):
        services[f"fcs{i}"] = _service("fcs", ["heli-fcs", "--config", FLEET_FILE, "--id", str(i)],
                                       [config, f"params:{DATA_DIR}/params"], depends_on=["router", "world"],
                                       system_id=i)
    return {"services": services, "volumes": {"params": {}, "runs": {}}}


STACK_VERSION = "3.8"  # the compose file format `docker stack deploy` of engine 20.10 reads
STACK_NETWORK = "fleet"
STACK_RESTART = {"condition": "any", "delay": "2s"}
PLACEMENT = {"gcs": "node.labels.heliform.ground == true"}
"""Where a service runs (any other: ``node.labels.heliform.vehicles == true``): the world, the
router and every controller together (lockstep: the world waits for each of them every step),
the ground-station hub on the node that has the operator's network."""
VEHICLES_NODE = "node.labels.heliform.vehicles == true"


def stack_document(vehicles: int) -> dict:
    """The fleet of :func:`compose_document` for ``docker stack deploy``, as data.

    What changes: ``version`` (the stack reader wants one); no ``build``, ``restart`` or
    ``depends_on`` (swarm ignores them); ``deploy`` with the restart policy, DNS round robin
    (a service name is its task's address, as on a compose network) and the placement; the
    ``fleet`` overlay network; the fleet file and scenario as swarm ``configs`` mounted where
    the bind mount was; the GCS port published in host mode on the hub's node.
    """
    document = compose_document(vehicles, build_context=None)
    scenario = f"idle{vehicles}.toml"
    config_mount = f"./fleet:{CONFIG_DIR}:ro"
    for name, service in document["services"].items():
        service.pop("restart")
        service.pop("depends_on", None)
        service["volumes"] = [v for v in service["volumes"] if v != config_mount]
        if not service["volumes"]:
            service.pop("volumes")
        service["configs"] = [{"source": "fleet", "target": FLEET_FILE},
                              {"source": "scenario", "target": f"{CONFIG_DIR}/{scenario}"}]
        service["networks"] = [STACK_NETWORK]
        service["deploy"] = {"endpoint_mode": "dnsrr", "restart_policy": dict(STACK_RESTART),
                             "placement": {"constraints": [PLACEMENT.get(name, VEHICLES_NODE)]}}
    document["services"]["gcs"]["ports"] = [{"target": GCS_PORT, "published": GCS_PORT, "protocol": "udp",
                                              "mode": "host"}]
    return {"version": STACK_VERSION, "services": document["services"], "volumes": document["volumes"],
            "networks": {STACK_NETWORK: {"driver": "overlay", "attachable": True}},
            "configs": {"fleet": {"file": "./fleet/fleet.toml"}, "scenario": {"file": f"./fleet/{scenario}"}}}


def _scalar(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a YAML double-quoted scalar
    raise TypeError(f"cannot write {value!r} as a YAML scalar")


def render_yaml(document: dict, header: str = "") -> str:
    """Block-style YAML of nested dicts; lists of scalars in flow style, lists of dicts in block
    style, empty dicts as ``{}``."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def emit(mapping: dict, indent: int) -> None:
        pad = "  " * indent
        for key, value in mapping.items():
            if isinstance(value, dict) and value:
                lines.append(f"{pad}{key}:")
                emit(value, indent + 1)
            elif isinstance(value, dict):
                lines.append(f"{pad}{key}: {{}}")
            elif isinstance(value, list) and any(isinstance(v, dict) for v in value):
                lines.append(f"{pad}{key}:")
                for item in value:  # a block sequence of mappings: "- k: v" then the other keys under it
                    start = len(lines)
                    emit(item, indent + 2)
                    lines[start] = f"{pad}  - {lines[start].lstrip()}"
            elif isinstance(value, list):
                lines.append(f"{pad}{key}: [{', '.join(_scalar(v) for v in value)}]")
            else:
                lines.append(f"{pad}{key}: {_scalar(value)}")

    emit(document, 0)
    return "\n".join(lines) + "\n"


def write_compose(out: Path, vehicles: int, realtime: bool = False, build_context: str | None = "auto",
                  secure: bool = False, stack: bool = False) -> list[Path]:
    """Write ``out`` (the compose file) and its ``fleet/`` folder; return the written paths.

    ``secure``: also ``fleet/zenoh-secure`` (reused when it exists) and ``[zenoh.security]``
    in the fleet file (:func:`gcs_tools.fleet.secure.secure_generated_fleet`).

    ``stack``: the document for ``docker stack deploy`` (:func:`stack_document`); not with
    ``secure`` (its credentials would have to be swarm secrets), which raises ValueError.

    ``build_context`` is the repository relative to ``out``'s folder; "auto" finds it when this
    package runs from a checkout, None leaves ``build:`` out.

    ``fleet/fleet.toml`` wires the services by name (:data:`WIRING`); ``fleet/idle<N>.toml`` is
    the scenario (:func:`gcs_tools.fleet.up.idle_scenario`). The fleet file is loaded once
    written, so a file that would not validate is never left behind silently.
    """
    from gcs_tools.fleet.secure import DEFAULT_DIR, secure_generated_fleet
    from gcs_tools.fleet.up import idle_scenario
    from heliform.fleet import load_fleet

    if stack and secure:
        raise ValueError("--stack and --secure together are not supported: the Zenoh credentials of --secure "
                         "would have to be swarm secrets")
    out = Path(out)
    if stack:
        document = stack_document(vehicles)
    else:
        document = compose_document(vehicles, _build_context(out) if build_context == "auto" else build_context)
    fleet_dir = out.parent / "fleet"
    scenario = idle_scenario(fleet_dir / f"idle{vehicles}.toml", vehicles)
    clock = "realtime" if realtime else "lockstep"
    options = f"{' --realtime' if realtime else ''}{' --secure' if secure else ''}{' --stack' if stack else ''}"
    command = f"heli-fleet compose --vehicles {vehicles}{options}"
    fleet = write_fleet_file(fleet_dir / "fleet.toml", scenario.name, name="compose", clock=clock, speed=1.0,
                             base_port=4560, zenoh_port=ZENOH_PORT, gcs_port=GCS_PORT, api_base_port=14540,
                             on_timeout="drop", step_timeout_s=5.0, wiring=WIRING, params_dir=f"{DATA_DIR}/params",
                             header=f"Generated by `{command}`: the compose services by name (docs/deploy.md).")
    if secure:
        secure_generated_fleet(fleet)
    load_fleet(fleet)
    header = (f"Generated by `{command}`; regenerate rather than edit (docs/deploy.md).\n"
              "Build the image first (from the repository root): docker build -f docker/Dockerfile -t heliform .\n"
              f"Then: docker compose -f {out.name} up. A ground station reaches the fleet on UDP {GCS_PORT} of this "
              "host;\ntelemetry logs (.tlog per system) land in the runs volume.")
    if stack:
        header = (f"Generated by `{command}`; regenerate rather than edit (docs/deploy.md).\n"
                  "On a swarm whose nodes have the image heliform:latest and the labels heliform.vehicles=true\n"
                  "(world, router, controllers) and heliform.ground=true (the hub), from this folder:\n"
                  f"docker stack deploy -c {out.name} heliform. A ground station reaches the fleet on UDP {GCS_PORT} "
                  "of the\nhub's node; telemetry logs (.tlog per system) land in its runs volume.")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_yaml(document, header))
    return [out, fleet, scenario, *([fleet_dir / DEFAULT_DIR] if secure else [])]


def _build_context(out: Path) -> str | None:
    """The repository root relative to ``out``'s folder when this package runs from a checkout
    that has ``docker/Dockerfile``; None otherwise (an installed package: image only)."""
    import os

    root = Path(__file__).resolve().parent.parent
    if not (root / "docker" / "Dockerfile").is_file():
        return None
    return Path(os.path.relpath(root, out.resolve().parent)).as_posix()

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
Start order: ``gcs`` and ``router`` first; ``world`` once both are healthy; the leader and the
followers once the world is healthy (:mod:`gcs_tools.fleet.health` is each container's probe).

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

__all__ = ["CONFIG_DIR", "DATA_DIR", "compose_document", "render_yaml", "write_compose"]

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


def _service(role: str, command: list[str], volumes: list[str], depends_on: dict | None = None,
             system_id: int | None = None, build: dict | None = None) -> dict:
    environment = {"HELIFORM_ROLE": role, "HELIFORM_FLEET": FLEET_FILE}
    if system_id is not None:
        environment["HELIFORM_ID"] = str(system_id)
    service: dict = {"image": IMAGE}
    if build is not None:
        service["build"] = build
    service.update({"init": True, "command": command, "environment": environment, "volumes": volumes,
                    "healthcheck": dict(HEALTHCHECK)})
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


def _scalar(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a YAML double-quoted scalar
    raise TypeError(f"cannot write {value!r} as a YAML scalar")


def render_yaml(document: dict, header: str = "") -> str:
    """Block-style YAML of nested dicts; lists of scalars in flow style, empty dicts as ``{}``."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def emit(mapping: dict, indent: int) -> None:
        pad = "  " * indent
        for key, value in mapping.items():
            if isinstance(value, dict) and value:
                lines.append(f"{pad}{key}:")
                emit(value, indent + 1)
            elif isinstance(value, dict):
                lines.append(f"{pad}{key}: {{}}")
            elif isinstance(value, list):
                lines.append(f"{pad}{key}: [{', '.join(_scalar(v) for v in value)}]")
            else:
                lines.append(f"{pad}{key}: {_scalar(value)}")

    emit(document, 0)
    return "\n".join(lines) + "\n"


def write_compose(out: Path, vehicles: int, realtime: bool = False, build_context: str | None = "auto",
                  secure: bool = False) -> list[Path]:
    """Write ``out`` (the compose file) and its ``fleet/`` folder; return the written paths.

    ``secure``: also ``fleet/zenoh-secure`` (reused when it exists) and ``[zenoh.security]``
    in the fleet file (:func:`gcs_tools.fleet.secure.secure_generated_fleet`).

    ``build_context`` is the repository relative to ``out``'s folder; "auto" finds it when this
    package runs from a checkout, None leaves ``build:`` out.

    ``fleet/fleet.toml`` wires the services by name (:data:`WIRING`); ``fleet/idle<N>.toml`` is
    the scenario (:func:`gcs_tools.fleet.up.idle_scenario`). The fleet file is loaded once
    written, so a file that would not validate is never left behind silently.
    """
    from gcs_tools.fleet.secure import DEFAULT_DIR, secure_generated_fleet
    from gcs_tools.fleet.up import idle_scenario
    from heliform.fleet import load_fleet

    out = Path(out)
    document = compose_document(vehicles, _build_context(out) if build_context == "auto" else build_context)
    fleet_dir = out.parent / "fleet"
    scenario = idle_scenario(fleet_dir / f"idle{vehicles}.toml", vehicles)
    clock = "realtime" if realtime else "lockstep"
    options = f"{' --realtime' if realtime else ''}{' --secure' if secure else ''}"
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

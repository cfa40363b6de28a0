"""Fleet files (FLEET.toml): how a SITL fleet's processes find and talk to each other.

A fleet file names a scenario (what is flown: graph, slots, leader path, disturbances,
uncertainty, controller gains) and says how the processes are wired::

    [fleet]
    name = "demo"                 # Zenoh key prefix heliform/<name>/...
    scenario = "paper"            # shipped name or path (relative to this file)
    clock = "lockstep"            # or "realtime" (paced by the wall clock, never waiting)
    speed = 0.0                   # lockstep pacing: 0 = as fast as possible, X = X times real time
    seed = 1                      # disturbance seed (default: the scenario's)
    rt_priority = 0               # realtime clock: SCHED_FIFO priority (1..99) the world and every
                                  # heli-fcs ask for (needs CAP_SYS_NICE); 0 = normal scheduling
    vehicles_per_process = 1      # heli-fleet up on one machine: followers per heli-fcs process
                                  # (fcs.host; 1 = one process per vehicle, as PX4 SITL; > 1 in
                                  # lockstep only)
    share_plant_connection = true # a heli-fcs with several vehicles over TCP carries their plant
                                  # links on one connection (docs/world.md); false: one each
    spin_wait_us = 0              # lockstep: wall us the world and every heli-fcs poll for the other's
                                  # messages before they sleep (heliform.busy_poll): worth it only
                                  # with a core for each of them; heli-fleet up sets it then
    neighbour_timeout_s = 1.0     # lockstep: wall seconds a heli-fcs waits at most for its neighbours'
                                  # states (its NB_TIMEOUT_S can only lower it); shorter than [world]
                                  # step_timeout_s, so a vehicle waiting for a dead neighbour still
                                  # answers in time (default: 1.0, or half step_timeout_s if less)

    [world]                       # heli-sitl serve
    host = "127.0.0.1"            # where the flight controllers reach the world (address or host name)
    listen_host = "127.0.0.1"     # address the world binds (default: host); "0.0.0.0" in a container
    transport = "tcp"             # "tcp" or "udp"
    base_port = 4560              # vehicle with system id S listens at base_port + S - 1 (PX4: 4560 + i)
    step_timeout_s = 2.0          # lockstep: wall seconds to wait for a vehicle's answer
    on_timeout = "fail"           # "fail": end the run naming the vehicle; "drop": it falls, the rest go on
    exchange = "due"              # "due": a state only when a loop of the participant runs (heliform.schedule);
                                  # "every_step": at every plant step
    hil_sensor_hz = 250.0         # HIL_SENSOR rate (ODOMETRY goes out at every exchange)
    hil_gps_hz = 10.0
    hil_state_hz = 50.0           # HIL_STATE_QUATERNION (PX4-compatible ground truth)
    # One world per host (docs/world.md, "Several worlds"): each host's fleet file names the
    # followers its world simulates, whether it serves the leader, and the other worlds.
    vehicles = [1, 2]             # default: every follower
    leader = true                 # this world serves the leader's link (default true)
    name = "a"                    # this world's name on the fleet clock (default "world")
    peers = ["b"]                 # the other worlds of the fleet (default none)
    lookahead_ticks = 8           # how many outer ticks it may run ahead of the slowest peer

    [zenoh]
    connect = ["tcp/127.0.0.1:7447"]   # every process connects as a client to these routers
    router_listen = ["tcp/127.0.0.1:7447"]   # what the launcher's embedded router listens on
    router_connect = []           # other hosts' routers this host's router connects to (several hosts)

    [zenoh.security]              # optional (docs/security.md; heli-fleet secure DIR writes the files)
    credentials_dir = "zenoh-secure"          # users.txt (router) + <user>.cred per process
    acl = true                    # each process may put only its own keys (default true with credentials)
    tls = true                    # then every connect / router_listen endpoint is tls/HOST:PORT
    ca_file = "zenoh-secure/ca.pem"
    router_cert_file = "zenoh-secure/router.pem"
    router_key_file = "zenoh-secure/router.key"

    [gcs]
    endpoints = ["udp:127.0.0.1:14550"]   # every vehicle streams here ...
    api_base_port = 14540                 # ... and to 127.0.0.1:(api_base_port + S)
    bind_host = "127.0.0.1"
    home_lat_deg = 47.397742
    home_lon_deg = 8.545594
    home_alt_m = 488.0
    # signing_key_file = "fleet.key"      # MAVLink 2 signing on: only commands signed with this key
                                          # (heliform.signing; heli-fleet keygen FILE writes one)

    [leader]
    system_id = 100

    [storage]
    params_dir = "params"         # per-vehicle parameter files (relative to this file)

System ids: followers are 1..n (``heli-fcs --id I``), the leader ``leader.system_id``.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

from heliform.config import ConfigError, Table
from heliform.scenario import Scenario, load_scenario
from heliform.zenoh_security import ZenohSecurity, parse_security

__all__ = ["Fleet", "load_fleet", "parse_fleet", "parse_udp_endpoint"]


def parse_udp_endpoint(text: str) -> tuple[str, int]:
    """``"udp:HOST:PORT"`` (or ``udpout:``) -> ``(host, port)``; ValueError otherwise."""
    scheme, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in ("udp", "udpout") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{text!r}: expected udp:HOST:PORT")
    return host.strip("[]"), int(port)


@dataclass(frozen=True)
class Fleet:
    """A validated fleet file.

    Attributes
    ----------
    scenario : Scenario
        What the fleet flies.
    n : int
        Number of followers (system ids 1..n).
    world_host, world_listen_host : str
        Where the controllers reach the world, and what the world binds (the same on one
        machine; a service name and ``0.0.0.0`` in a container deployment).
    """

    source: str
    name: str
    scenario: Scenario
    clock: str
    speed: float
    seed: int
    rt_priority: int
    vehicles_per_process: int
    share_plant_connection: bool
    spin_wait_us: int
    neighbour_timeout_s: float
    world_host: str
    world_listen_host: str
    transport: str
    base_port: int
    step_timeout_s: float
    on_timeout: str
    exchange: str
    hil_sensor_hz: float
    hil_gps_hz: float
    hil_state_hz: float
    world_vehicles: tuple[int, ...]
    world_leader: bool
    world_name: str
    world_peers: tuple[str, ...]
    world_lookahead_ticks: int
    zenoh_connect: tuple[str, ...]
    zenoh_router_listen: tuple[str, ...]
    zenoh_router_connect: tuple[str, ...]
    gcs_endpoints: tuple[str, ...]
    gcs_addresses: tuple[tuple[str, int], ...]
    api_base_port: int
    gcs_bind_host: str
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    leader_system_id: int
    params_dir: Path
    signing_key_path: Path | None = None
    zenoh_security: ZenohSecurity | None = None

    @property
    def n(self) -> int:
        return self.scenario.n

    @property
    def system_ids(self) -> list[int]:
        """Follower system ids, 1..n."""
        return list(range(1, self.n + 1))

    def request_scheduling(self) -> str | None:
        """Set this process's scheduling policy for the fleet's clock; return what to log, or None.

        Call it first thing, before any thread starts (Zenoh's included): Linux sets the policy
        per thread, and threads inherit it only when they start.

        - Real time with ``rt_priority`` set: SCHED_FIFO at that priority (needs CAP_SYS_NICE;
          refused, it runs with normal scheduling and says so).
        - Lockstep: SCHED_BATCH (no privilege needed). The processes hand the step to each other
          over sockets; a batch task woken by a message does not preempt the one that sent it,
          which finishes its work and blocks instead of being switched out in mid-send
          (docs/performance.md).
        """
        if self.clock == "lockstep":
            if hasattr(os, "SCHED_BATCH"):
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
            return None
        if self.rt_priority == 0:
            return None
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
        except (PermissionError, OSError) as exc:
            return (f"real-time priority {self.rt_priority} refused ({exc.strerror or exc}; needs CAP_SYS_NICE): "
                    "running with normal scheduling")
        return f"running with SCHED_FIFO priority {self.rt_priority}"

    def plant_port(self, system_id: int) -> int:
        """World port of the vehicle (or the leader) with ``system_id``."""
        return self.base_port + system_id - 1

    def key_prefix(self) -> str:
        """Zenoh key prefix of this fleet."""
        return f"heliform/{self.name}"


def _strings(t: Table, key: str, default: list[str]) -> tuple[str, ...]:
    value = t.data.get(key, default)
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise t.error(key, f"= {value!r}: must be an array of non-empty strings")
    return tuple(value)


def _host(t: Table, key: str, default: str) -> str:
    value = t.string(key, default=default)
    if not value or any(c.isspace() for c in value):
        raise t.error(key, f"= {value!r}: must be a host name or address")
    return value


def _endpoints(t: Table, key: str, tls: bool, default: tuple[str, ...] = ("tcp/127.0.0.1:7447",)) -> tuple[str, ...]:
    """``[zenoh] connect`` / ``router_listen`` / ``router_connect``: all ``tls/`` with TLS on, none without."""
    endpoints = _strings(t, key, list(default))
    for endpoint in endpoints:
        if tls != endpoint.startswith("tls/"):
            wanted = "tls/HOST:PORT ([zenoh.security] tls = true)" if tls else \
                "tcp/ or udp/ (tls/ needs [zenoh.security] tls = true and its files)"
            raise t.error(key, f"{endpoint!r}: must be {wanted}")
    return endpoints


def parse_fleet(root: Table, base_dir: Path | None = None, check_security_files: bool = True) -> Fleet:
    """Validate a fleet file; relative paths resolve against ``base_dir``.

    ``check_security_files``: check that ``[zenoh.security]``'s folder and CA file exist (off
    while ``heli-fleet secure`` writes them).
    """
    base = base_dir or Path(root.source).resolve().parent
    root.reject_unknown({"fleet", "world", "zenoh", "gcs", "leader", "storage"})
    f = root.table("fleet")
    f.reject_unknown({"name", "scenario", "clock", "speed", "seed", "rt_priority", "vehicles_per_process",
                     "share_plant_connection", "spin_wait_us", "neighbour_timeout_s"})
    name = f.string("name", default="demo")
    if not name.replace("-", "").replace("_", "").isalnum():
        raise f.error("name", f"= {name!r}: use letters, digits, - and _ only (it is a Zenoh key chunk)")
    scenario = _scenario(f, base)
    w = root.table("world", required=False)
    w.reject_unknown({"host", "listen_host", "transport", "base_port", "step_timeout_s", "on_timeout", "exchange",
                      "hil_sensor_hz", "hil_gps_hz", "hil_state_hz", "vehicles", "leader", "name", "peers",
                      "lookahead_ticks"})
    world_vehicles, world_name, world_peers = _world_split(w, scenario.n)
    z = root.table("zenoh", required=False)
    z.reject_unknown({"connect", "router_listen", "router_connect", "security"})
    security = parse_security(z.table("security", required=False), base, check_security_files)
    if world_peers and security is not None:
        raise w.error("peers", "several worlds with [zenoh.security]: not yet (the worlds have no credentials)")
    tls = security is not None and security.tls
    g = root.table("gcs", required=False)
    g.reject_unknown({"endpoints", "api_base_port", "bind_host", "home_lat_deg", "home_lon_deg", "home_alt_m",
                      "signing_key_file"})
    ld = root.table("leader", required=False)
    ld.reject_unknown({"system_id"})
    s = root.table("storage", required=False)
    s.reject_unknown({"params_dir"})
    step_timeout_s, neighbour_timeout_s = _timeouts(f, w)
    leader_id = ld.integer("system_id", default=100, ge=1, le=254)
    endpoints, addresses = _gcs_endpoints(g)
    world_host = _host(w, "host", "127.0.0.1")
    if leader_id <= scenario.n:
        raise ld.error("system_id", f"= {leader_id}: collides with a follower id (1..{scenario.n})")
    return Fleet(
        source=root.source,
        name=name,
        scenario=scenario,
        clock=f.string("clock", default="lockstep", choices=("lockstep", "realtime")),
        speed=f.number("speed", 0.0, ge=0.0),
        seed=f.integer("seed", default=scenario.seed, ge=0),
        rt_priority=f.integer("rt_priority", default=0, ge=0, le=99),
        vehicles_per_process=_vehicles_per_process(f),
        share_plant_connection=f.boolean("share_plant_connection", default=True),
        spin_wait_us=_spin_wait_us(f), neighbour_timeout_s=neighbour_timeout_s,
        world_host=world_host,
        world_listen_host=_host(w, "listen_host", world_host),
        transport=w.string("transport", default="tcp", choices=("tcp", "udp")),
        base_port=w.integer("base_port", default=4560, ge=1024, le=65000),
        step_timeout_s=step_timeout_s,
        on_timeout=w.string("on_timeout", default="fail", choices=("fail", "drop")),
        exchange=w.string("exchange", default="due", choices=("due", "every_step")),
        hil_sensor_hz=w.number("hil_sensor_hz", 250.0, gt=0.0),
        hil_gps_hz=w.number("hil_gps_hz", 10.0, gt=0.0),
        hil_state_hz=w.number("hil_state_hz", 50.0, gt=0.0),
        world_vehicles=world_vehicles,
        world_leader=w.boolean("leader", default=True),
        world_name=world_name,
        world_peers=world_peers,
        world_lookahead_ticks=w.integer("lookahead_ticks", default=8, ge=1, le=15),
        zenoh_connect=_endpoints(z, "connect", tls),
        zenoh_router_listen=_endpoints(z, "router_listen", tls),
        zenoh_router_connect=_endpoints(z, "router_connect", tls, default=()),
        gcs_endpoints=endpoints,
        gcs_addresses=addresses,
        api_base_port=g.integer("api_base_port", default=14540, ge=1024, le=65000),
        gcs_bind_host=g.string("bind_host", default="127.0.0.1"),
        home_lat_deg=g.number("home_lat_deg", 47.397742, ge=-90.0, le=90.0),
        home_lon_deg=g.number("home_lon_deg", 8.545594, ge=-180.0, le=180.0),
        home_alt_m=g.number("home_alt_m", 488.0),
        leader_system_id=leader_id,
        params_dir=base / s.string("params_dir", default="params"),
        signing_key_path=_signing_key_path(g, base),
        zenoh_security=security,
    )


def _scenario(f: Table, base: Path) -> Scenario:
    """``[fleet] scenario``: a scenario file (relative to ``base``) or a shipped scenario's name."""
    scenario_ref = f.string("scenario")
    candidate = base / scenario_ref
    try:
        return load_scenario(candidate if candidate.suffix == ".toml" else scenario_ref)
    except ConfigError as exc:
        if exc.source == scenario_ref:  # an unknown shipped name: the fleet file's fault
            raise f.error("scenario", exc.message) from None
        raise


def _gcs_endpoints(g: Table) -> tuple[tuple[str, ...], tuple[tuple[str, int], ...]]:
    """``[gcs] endpoints`` (``udp:HOST:PORT`` strings) and their (host, port) addresses."""
    endpoints = _strings(g, "endpoints", ["udp:127.0.0.1:14550"])
    try:
        addresses = tuple(parse_udp_endpoint(e) for e in endpoints)
    except ValueError as exc:
        raise g.error("endpoints", str(exc)) from None
    return endpoints, addresses


def _vehicles_per_process(f: Table) -> int:
    """``[fleet] vehicles_per_process``: more than 1 only with the lockstep clock."""
    k = f.integer("vehicles_per_process", default=1, ge=1, le=64)
    _lockstep_only(f, "vehicles_per_process", k > 1, f"= {k}: several vehicles per process need clock = "
                   "\"lockstep\" (in real time one vehicle's wait for its neighbours would hold up the others)")
    return k


def _spin_wait_us(f: Table) -> int:
    """``[fleet] spin_wait_us``: 0 to 20,000 us, more than 0 only with the lockstep clock."""
    us = f.integer("spin_wait_us", default=0, ge=0, le=20_000)
    _lockstep_only(f, "spin_wait_us", us > 0, f"= {us}: busy polling is for the lockstep clock (in real time a "
                   "process would burn its core between the ticks)")
    return us


def _timeouts(f: Table, w: Table) -> tuple[float, float]:
    """``[world] step_timeout_s`` and ``[fleet] neighbour_timeout_s``, the second shorter.

    A follower waits for its neighbours' states before it answers the world; were that wait as
    long as the world's for the answer, a dead neighbour would get the waiting vehicle dropped
    (or the run ended) in its place (docs/reliability.md)."""
    step = w.number("step_timeout_s", 2.0, gt=0.0)
    if "neighbour_timeout_s" not in f:
        return step, min(1.0, step / 2.0)
    wait = f.number("neighbour_timeout_s", gt=0.0)
    if wait >= step:
        at = f"{w.source}:{w.line('step_timeout_s')}" if "step_timeout_s" in w else "default"
        raise f.error("neighbour_timeout_s", f"= {wait!r}: must be shorter than {w.name('step_timeout_s')} = "
                      f"{step!r} ({at}): a follower's wait for its neighbours must end before the world's "
                      "wait for its answer, or a dead neighbour gets the waiting vehicle blamed")
    return step, wait


def _lockstep_only(f: Table, key: str, used: bool, why: str) -> None:
    """Refuse ``[fleet] key`` (naming it and its line, with ``why``) when ``used`` and the clock is not lockstep."""
    if used and f.string("clock", default="lockstep") != "lockstep":
        raise f.error(key, why)


def _world_split(w: Table, n: int) -> tuple[tuple[int, ...], str, tuple[str, ...]]:
    """``[world] vehicles``, ``name`` and ``peers``, checked."""
    vehicles = w.data.get("vehicles", list(range(1, n + 1)))
    if (not isinstance(vehicles, list) or not vehicles
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in vehicles)):
        raise w.error("vehicles", f"= {vehicles!r}: a non-empty list of follower system ids")
    if sorted(set(vehicles)) != sorted(vehicles) or not all(1 <= v <= n for v in vehicles):
        raise w.error("vehicles", f"= {vehicles}: distinct follower ids within 1..{n}")
    name = w.string("name", default="world")
    peers = _strings(w, "peers", [])
    for world in (name, *peers):
        if not world.replace("-", "").replace("_", "").isalnum():
            raise w.error("peers" if world != name else "name",
                          f"{world!r}: use letters, digits, - and _ only (a Zenoh key chunk)")
    if name in peers or len(set(peers)) != len(peers):
        raise w.error("peers", f"= {list(peers)}: other worlds, each once, not this one ({name!r})")
    return tuple(sorted(vehicles)), name, tuple(peers)


def _signing_key_path(g: Table, base: Path) -> Path | None:
    """``[gcs] signing_key_file`` (relative to the fleet file), checked to hold a usable key."""
    if "signing_key_file" not in g:
        return None
    from heliform.signing import SigningKeyError, load_signing_key  # 1.5-2 s (the dialect): only when used

    path = base / g.string("signing_key_file")
    try:
        load_signing_key(path)
    except SigningKeyError as exc:
        raise g.error("signing_key_file", str(exc)) from None
    return path


def load_fleet(path: str | Path, check_security_files: bool = True) -> Fleet:
    """Read and validate a fleet file (``check_security_files``: see :func:`parse_fleet`)."""
    path = Path(path)
    return parse_fleet(Table.from_file(path), path.resolve().parent, check_security_files)

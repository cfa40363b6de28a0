"""Command line of ``heli-gcs``, the ground-station tool (over :class:`gcs_tools.station.ground_station.GroundStation`).

Exit status: 0 when every vehicle accepted; 1 when a vehicle refused (its reason is printed);
3 when the fleet or a vehicle is unreachable (no answer); 2 for usage errors and bad files.
``heli-gcs web`` (:mod:`gcs_tools.web.server`, ``docs/web.md``) serves until Ctrl-C or SIGTERM and
exits 0; 2 when its HTTP port is taken or ``--replay`` names no run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from gcs_tools.station.ground_station import Answer, FleetUnreachableError, GroundStation, parse_endpoint
from heliform.config import ConfigError
from heliform.fleet import Fleet, load_fleet
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode
from heliform.signing import SigningKeyError, load_signing_key

__all__ = ["main"]

M = mavlink
EXIT_REFUSED, EXIT_USAGE, EXIT_UNREACHABLE = 1, 2, 3
GCS_PORT = 14550
"""The fleet's GCS port on one machine (heli-fleet up: 14550 + --port-offset)."""
PORT_OFFSET_MAX = 65535 - (14540 + 100)
"""The largest --port-offset whose ports all fit in 65535 (the leader's API port, 14540 + 100, is the highest)."""
SETTLE_S = 1.5
"""Without a fleet file, discovery listens this long (wall s; a heartbeat period is 1 s) for every vehicle."""


def _id_list(text: str) -> list[int]:
    """``--ids 1,3``: system ids 1..254, comma-separated."""
    try:
        ids = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected system ids like 1,3, got {text!r}") from None
    bad = [i for i in ids if not 1 <= i <= 254]
    if bad:
        raise argparse.ArgumentTypeError(f"system id {bad[0]} outside 1..254")
    return ids


def _system_id(text: str) -> int:
    """``--id I``: one system id."""
    ids = _id_list(text)
    if len(ids) != 1:
        raise argparse.ArgumentTypeError(f"one system id, got {text!r} (--ids I,J names several)")
    return ids[0]


def _bounded(low: float, high: float | None = None, kind: type = float):
    """An argparse type: a number in low..high (inclusive; high None: no bound)."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (value >= low and (high is None or value <= high)) or value != value:
            span = f"{low:g}..{high:g}" if high is not None else f">= {low:g}"
            raise argparse.ArgumentTypeError(f"{text}: must be {span}")
        return value
    return parse


def _targets(p: argparse.ArgumentParser) -> None:
    """``--all``, ``--ids 1,3`` or ``--id I`` (repeatable): the followers a command goes to."""
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--all", action="store_true",
                       help="the whole fleet: every follower of --fleet/--run, else 1..the highest id heard")
    group.add_argument("--ids", type=_id_list, metavar="I,J", help="these followers only (comma-separated)")
    group.add_argument("--id", type=_system_id, action="append", dest="id_list", metavar="I",
                       help="follower I (repeatable)")


def _add_status(sub: argparse._SubParsersAction) -> None:
    """``status``: the live table or one snapshot."""
    status = sub.add_parser("status", help="live table of every vehicle (--once --json: one snapshot)")
    status.add_argument("--once", action="store_true", help="one snapshot, then exit")
    status.add_argument("--json", action="store_true", help="print JSON (a list of vehicles)")
    status.add_argument("--duration", type=_bounded(0.0), help="stop the live table after S wall seconds")
    status.add_argument("--rate", type=_bounded(0.1, 100.0), default=2.0, help="refreshes per second (default 2)")


def _add_follower_commands(sub: argparse._SubParsersAction) -> None:
    """``arm``, ``disarm``, ``land``, ``hold``, ``takeoff``, ``mode``: one command to followers."""
    for name, text in (("arm", "arm"), ("disarm", "disarm (on the ground)"), ("land", "land (and disarm)"),
                       ("hold", "hold position (HOLD mode)")):
        _targets(sub.add_parser(name, help=text))
    takeoff = sub.add_parser("takeoff", help="climb to an altitude, then HOLD")
    takeoff.add_argument("--alt", type=float, required=True, help="altitude above home, m")
    _targets(takeoff)
    mode = sub.add_parser("mode", help="set a flight mode (HOLD, FORMATION, LAND, RTL, TAKEOFF, MISSION)")
    mode.add_argument("name", type=str.upper, choices=[m.name for m in Mode])
    _targets(mode)


def _add_formation(sub: argparse._SubParsersAction) -> None:
    """``formation set``."""
    formation = sub.add_parser("formation", help="formations (heliform dialect)")
    fsub = formation.add_subparsers(dest="formation_command", required=True)
    fset = fsub.add_parser("set", help="compute slots, check the graph, send, wait for every acknowledgement")
    fset.add_argument("--shape", required=True, help="line, wedge, square, circle, or a FILE.toml")
    fset.add_argument("--spacing", type=float, default=4.0, help="m between neighbouring slots (default 4)")
    fset.add_argument("--graph", default="current", help="chain, star, tree, FILE.toml, or current (default)")
    fset.add_argument("--at", default="+2", help="activation: +S from now, or S on the link clock (default +2)")
    fset.add_argument("--transition", type=float, default=5.0, help="reshape duration, s of link time (default 5)")
    fset.add_argument("--down", type=float, default=0.0, help="add this down offset to every slot, m")
    fset.add_argument("--no-check", action="store_true",
                      help="send even if the graph has no spanning tree (to see the vehicles refuse it)")


def _add_leader(sub: argparse._SubParsersAction) -> None:
    """``leader goto|circle|figure8|path``: the virtual leader."""
    leader = sub.add_parser("leader", help="command the virtual leader")
    lsub = leader.add_subparsers(dest="leader_command", required=True)
    goto = lsub.add_parser("goto", help="move smoothly to a point and hold")
    for axis in ("north", "east", "down"):
        goto.add_argument(axis, type=float, help=f"{axis}, m from home")
    goto.add_argument("--speed", type=float, help="peak speed of the move, m/s")
    circle = lsub.add_parser("circle", help="a level circle through the leader, centre --radius north of it")
    circle.add_argument("--radius", type=float, required=True, help="m")
    circle.add_argument("--speed", type=float, required=True, help="m/s; negative: anticlockwise")
    circle.add_argument("--ramp", type=float, default=5.0, help="s to reach the speed (default 5)")
    figure8 = lsub.add_parser("figure8", help="a level figure eight crossing at the leader")
    figure8.add_argument("--a", type=float, default=10.0, help="north half-width, m (default 10)")
    figure8.add_argument("--b", type=float, default=6.0, help="east width of a lobe, m (default 6)")
    figure8.add_argument("--speed", type=float, default=1.0, help="speed at the crossing, m/s (default 1)")
    figure8.add_argument("--ramp", type=float, default=5.0, help="s to reach the speed (default 5)")
    path = lsub.add_parser("path", help="upload a path file (mission protocol) and fly it, stopping at each point")
    path.add_argument("file", help="TOML: [path] speed_mps, waypoints_ned_m")
    path.add_argument("--no-wait", action="store_true", help="return once started (default: until the last point)")


def _add_param(sub: argparse._SubParsersAction) -> None:
    """``param get|set|list|diff``."""
    param = sub.add_parser("param", help="parameters per vehicle or fleet-wide")
    psub = param.add_subparsers(dest="param_command", required=True)
    pget = psub.add_parser("get", help="read one parameter")
    pget.add_argument("name")
    _targets(pget)
    pset = psub.add_parser("set", help="change one parameter")
    pset.add_argument("name")
    pset.add_argument("value", type=float)
    _targets(pset)
    plist = psub.add_parser("list", help="every parameter")
    _targets(plist)
    plist.add_argument("--json", action="store_true")
    pdiff = psub.add_parser("diff", help="parameters that differ between vehicles or from the defaults")
    _targets(pdiff)


def _add_viewers(sub: argparse._SubParsersAction) -> None:
    """``web`` (live view or replay) and ``plot`` (figures of a recorded run)."""
    web = sub.add_parser("web", help="a live view of the fleet in the browser, or the replay of a recorded run")
    web.add_argument("--port", type=int, default=8080, help="HTTP port on 127.0.0.1 (default 8080; 0: any free one)")
    web.add_argument("--replay", type=Path, metavar="RUN_DIR",
                     help="replay this recorded run (heli-fleet up/demo/sim --out DIR) instead of the live fleet")
    web.add_argument("--rate", type=float, default=10.0, help="live frames per second, 1..20 (default 10)")
    web.add_argument("--verbose", action="store_true", help="log every HTTP request to stderr")

    plot = sub.add_parser("plot", help="the figures of a recorded run directory (or its timeseries.npz)")
    plot.add_argument("run", type=Path)
    plot.add_argument("--out", type=Path, help="where to write the PNGs (default: the run directory)")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="heli-gcs", description="Ground station for a heliform fleet (MAVLink 2).")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--fleet", type=Path, metavar="FLEET.toml",
                       help="the fleet to command: its GCS port (the first [gcs] endpoint) and its followers")
    where.add_argument("--run", type=Path, metavar="DIR",
                       help="the fleet of this heli-fleet up run directory (its config/fleet.toml)")
    where.add_argument("--port-offset", type=_bounded(0, PORT_OFFSET_MAX, int), metavar="K",
                       help="the fleet heli-fleet up --port-offset K started: listen on 14550 + K")
    parser.add_argument("--listen", metavar="HOST:PORT",
                        help="bind and listen here, like QGroundControl (default: the GCS port of --fleet/--run, "
                             "else 127.0.0.1:14550 + --port-offset)")
    parser.add_argument("--connect", metavar="udp:HOST:PORT",
                        help="instead, send heartbeats to this address and talk to whoever answers")
    parser.add_argument("--wait", type=_bounded(0.1, 3600.0), default=5.0, metavar="S",
                        help="wall s to wait for every vehicle of the fleet (default 5)")
    parser.add_argument("--key", type=Path, metavar="FILE",
                        help="sign every message with this key file (a fleet with [gcs] signing_key_file)")
    sub = parser.add_subparsers(dest="command", required=True)

    for add in (_add_status, _add_follower_commands, _add_formation, _add_leader, _add_param, _add_viewers):
        add(sub)
    return parser


def _load_fleet(args: argparse.Namespace) -> Fleet | None:
    """The fleet of ``--fleet`` or ``--run`` (None without either).

    Raises
    ------
    ConfigError
        The file is missing or malformed (its field and line named).
    ValueError
        ``--run`` names no run directory.
    """
    if args.run is not None:
        path = args.run / "config" / "fleet.toml"
        if not path.is_file():
            raise ValueError(f"--run {args.run}: no config/fleet.toml (a run directory of heli-fleet up)")
    elif args.fleet is not None:
        path = args.fleet
    else:
        return None
    return load_fleet(path, check_security_files=False)


def _listen_address(args: argparse.Namespace, fleet: Fleet | None) -> tuple[str, int]:
    """``--listen``, else the fleet's GCS port, else 127.0.0.1:14550 + ``--port-offset``."""
    if args.listen is not None:
        return parse_endpoint(args.listen)
    if fleet is not None:
        if not fleet.gcs_addresses:
            raise ValueError(f"{fleet.source}: [gcs] endpoints is empty: give --listen")
        return fleet.gcs_addresses[0]
    return "127.0.0.1", GCS_PORT + (args.port_offset or 0)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``heli-gcs``."""
    args = _parser().parse_args(argv)
    if args.command == "plot":
        return _plot(args)
    if args.command == "web" and not 1.0 <= args.rate <= 20.0:
        print(f"heli-gcs web: --rate {args.rate:g}: must be 1..20 frames per second", file=sys.stderr)
        return EXIT_USAGE
    if args.command == "web" and args.replay is not None:
        return _web_replay(args)
    if args.listen is not None and args.port_offset is not None:
        print("heli-gcs: --listen and --port-offset both name the port: give one", file=sys.stderr)
        return EXIT_USAGE
    try:
        fleet = _load_fleet(args)
        listen = _listen_address(args, fleet)
        connect = parse_endpoint(args.connect) if args.connect else None
        targets = _named_targets(args, fleet)
    except (ConfigError, ValueError) as exc:
        print(f"heli-gcs: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        key = load_signing_key(args.key) if args.key is not None else None
    except SigningKeyError as exc:
        print(f"heli-gcs: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        gs = GroundStation(listen=listen, connect=connect, signing_key=key)
    except OSError as exc:
        print(f"heli-gcs: cannot listen on {listen[0]}:{listen[1]}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    with gs:
        if args.command == "web":  # no discovery: the page shows a fleet that is not (yet) there
            where = connect or listen
            return _web_live(gs, f"udp {where[0]}:{where[1]}" + (" (connect)" if connect else ""), args)
        try:
            leader = fleet.leader_system_id if fleet is not None else None
            wanted = {leader} if args.command == "leader" and leader else targets
            if args.command == "status" and targets is not None and leader:
                wanted = [*targets, leader]
            followers = gs.discover(args.wait, settle_s=SETTLE_S, expected=wanted)
            return _dispatch(gs, followers, args, fleet)
        except FleetUnreachableError as exc:
            print(f"heli-gcs: fleet unreachable: {exc}", file=sys.stderr)
            return EXIT_UNREACHABLE
        except (ConfigError, ValueError) as exc:
            print(f"heli-gcs: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except KeyboardInterrupt:
            return 0


def _named_targets(args: argparse.Namespace, fleet: Fleet | None) -> list[int] | None:
    """The followers the command names before anything is heard: ``--ids``/``--id``, or with a
    fleet file every follower of it (``--all``, ``status``, ``formation``); None: found by discovery.

    Raises
    ------
    ValueError
        An id the fleet file does not have.
    """
    explicit = getattr(args, "ids", None) or getattr(args, "id_list", None)
    if explicit:
        explicit = sorted(set(explicit))
        if fleet is not None and explicit[-1] > fleet.n:
            outside = [i for i in explicit if i > fleet.n]
            raise ValueError(f"follower(s) {_ids_text(outside)} not in the fleet ({fleet.source}: 1..{fleet.n})")
        return explicit
    return fleet.system_ids if fleet is not None else None


def _ids_text(ids: list[int]) -> str:
    return ", ".join(map(str, ids))


def _dispatch(gs: GroundStation, followers: list[int], args: argparse.Namespace, fleet: Fleet | None = None) -> int:
    command = args.command
    if command == "leader":
        return _leader(gs, args)
    if command == "status" and not args.once:  # the live table shows who is there, and who comes later
        return _status(gs, followers, args)
    named = _named_targets(args, fleet)
    everyone = named if named is not None else list(range(1, (followers or [0])[-1] + 1))
    heard = [s for s in everyone if s in gs.vehicles and gs.vehicles[s].heartbeat is not None]
    missing = [s for s in everyone if s not in heard]
    if not heard:
        raise FleetUnreachableError(f"no follower heard (wanted {_ids_text(everyone)})" if everyone else
                                    "no follower heard")
    if missing and not _acts_on_the_heard(args):
        print(f"heli-gcs: follower(s) {_ids_text(missing)} not heard within {args.wait:g} s: nothing sent "
              f"(--ids {','.join(map(str, heard))} commands the others)", file=sys.stderr)
        return EXIT_UNREACHABLE
    code = _act(gs, heard, args)
    if missing:
        print(f"heli-gcs: follower(s) {_ids_text(missing)} not heard within {args.wait:g} s: "
              f"{command} went to {_ids_text(heard)} only", file=sys.stderr)
        return code if code == EXIT_USAGE else EXIT_UNREACHABLE
    return code


def _acts_on_the_heard(args: argparse.Namespace) -> bool:
    """Whether the command goes to the followers heard when some of the fleet are not: the ones that
    make the fleet safer (land, hold, disarm) and the ones that only read (status, param get, list,
    diff). The ones that start something (arm, takeoff, mode, formation, param set) go to none then."""
    if args.command == "param":
        return args.param_command != "set"
    return args.command in ("status", "land", "hold", "disarm")


def _act(gs: GroundStation, ids: list[int], args: argparse.Namespace) -> int:
    """Run the command on the followers ``ids`` (all heard)."""
    command = args.command
    if command == "status":
        return _status(gs, ids, args)
    if command == "param":
        return _param(gs, ids, args)
    if command == "formation":
        return _formation(gs, ids, args)
    if command == "arm":
        answers = gs.action.arm(ids)
    elif command == "disarm":
        answers = gs.action.disarm(ids)
    elif command == "takeoff":
        answers = gs.action.takeoff(ids, args.alt)
    elif command == "land":
        answers = gs.action.land(ids)
    elif command == "hold":
        answers = gs.action.hold(ids)
    else:  # mode
        answers = gs.action.set_mode(ids, Mode[args.name])
    return _report(answers)


def _report(answers: list[Answer]) -> int:
    """Print each answer; the exit status for all of them."""
    for answer in answers:
        print(answer.describe())
    if any(a.result is None for a in answers):
        return EXIT_UNREACHABLE
    return 0 if all(a.accepted for a in answers) else EXIT_REFUSED


# -- status -------------------------------------------------------------------------------------
STATUS_STREAMS = (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                  M.MAVLINK_MSG_ID_HELIFORM_FORMATION_STATUS)


def _status(gs: GroundStation, followers: list[int], args: argparse.Namespace) -> int:
    if args.once:
        gs.action.request(followers, STATUS_STREAMS)
        if 100 in gs.vehicles:
            gs.action.request([100], (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,))
        rows = gs.snapshot()
        print(json.dumps(rows, indent=1) if args.json else _table(rows))
        return 0
    end = None if args.duration is None else time.monotonic() + args.duration
    period = 1.0 / max(args.rate, 0.1)
    while end is None or time.monotonic() < end:
        gs.pump(period)
        rows = gs.snapshot()
        if args.json:
            print(json.dumps(rows), flush=True)
        else:
            sys.stdout.write("\x1b[H\x1b[J" + _table(rows) + "\n")
            sys.stdout.flush()
    return 0


def _table(rows: list[dict]) -> str:
    """The status table as text."""
    head = f"{'id':>3} {'mode':<9} {'arm':<3} {'north':>7} {'east':>7} {'alt':>6} {'form':>5} {'err m':>7} " \
           f"{'nb':>2} {'age ms':>6} {'link':<9} {'overrun':>7}"
    lines = [head]
    for r in rows:
        p = r["position_ned_m"] or [math.nan] * 3
        err = r["formation_error_m"]
        link = "LOST" if r["link"]["lost"] else f"ok {r['link']['heartbeat_age_s'] or 0:.1f}s"
        lines.append(
            f"{r['id']:>3} {r['mode']:<9} {'yes' if r['armed'] else 'no':<3} {p[0]:>7.2f} {p[1]:>7.2f} {-p[2]:>6.2f} "
            f"{_dash(r['formation_id']):>5} {_dash(err, '.3f'):>7} {_dash(r['neighbours']):>2} "
            f"{_dash(r['neighbour_age_max_ms']):>6} {link:<9} {_dash(r['loop_overruns']):>7}")
    return "\n".join(lines)


def _dash(value, fmt: str = "") -> str:
    return "-" if value is None else format(value, fmt)


# -- formation ------------------------------------------------------------------------------------
def _formation(gs: GroundStation, followers: list[int], args: argparse.Namespace) -> int:
    from fcs.control.graph import GraphError
    from gcs_tools.station.fleet_commands import formation_order, send_formation

    order = formation_order(gs, followers, args.shape, args.spacing, args.graph, args.at, args.transition, args.down)
    if not args.no_check:
        try:
            order.graph()
        except GraphError as exc:
            print(f"heli-gcs: graph refused before sending: {exc}", file=sys.stderr)
            return EXIT_USAGE
    now_us = gs.link_time_us()
    answers = send_formation(gs, order)
    fid = gs.formation.last_id
    code = _report(answers)
    if code == 0:
        print(f"formation {fid} accepted by all {len(followers)} followers, in force at "
              f"t={order.activation_us / 1e6:.3f} s (link clock now {now_us / 1e6:.3f} s)")
    else:
        refused = [a.system_id for a in answers if not a.accepted]
        print(f"formation {fid} not in force: refused or unanswered by {', '.join(map(str, refused))}; "
              "cancelled on the others", file=sys.stderr)
    return code


# -- leader ---------------------------------------------------------------------------------------
def _leader(gs: GroundStation, args: argparse.Namespace) -> int:
    leader = gs.leader().system_id
    sub = args.leader_command
    if sub == "goto":
        if args.speed is not None:
            code = _report(gs.leader_path.set_speed(args.speed))
            if code:
                return code
        return _report([gs.leader_path.goto([args.north, args.east, args.down])])
    if sub == "path":
        return _leader_path(gs, leader, args)
    if sub == "circle":
        return _report(gs.leader_path.circle(args.radius, args.speed, args.ramp))
    return _report(gs.leader_path.figure8(args.a, args.b, args.speed, args.ramp))


def _leader_path(gs: GroundStation, leader: int, args: argparse.Namespace) -> int:
    """Upload the path (mission protocol), set the speed, start it; wait for the last waypoint."""
    from gcs_tools.station.fleet_commands import fly_leader_path
    from gcs_tools.station.formation_shapes import load_path

    points, speed = load_path(args.file)

    def reached(k: int) -> None:
        print(f"waypoint {k + 1}/{len(points)} reached: {points[k].tolist()}", flush=True)

    run = fly_leader_path(gs, points, speed, wait=not args.no_wait, on_reached=reached)
    code = _report(run.answers)
    if code or run.completed:
        return code
    print(f"heli-gcs: {run.reason}", file=sys.stderr)
    return EXIT_UNREACHABLE


# -- parameters -------------------------------------------------------------------------------------
def _param(gs: GroundStation, ids: list[int], args: argparse.Namespace) -> int:
    sub = args.param_command
    if sub == "get":
        missing = []
        for sysid in ids:
            value = gs.param.get(sysid, args.name)
            print(f"vehicle {sysid}: {args.name} = {'no answer' if value is None else f'{value:g}'}")
            if value is None:
                missing.append(sysid)
        return EXIT_UNREACHABLE if missing else 0
    if sub == "set":
        return _report([gs.param.set(sysid, args.name, args.value) for sysid in ids])
    tables = {sysid: gs.param.list_all(sysid) for sysid in ids}
    if sub == "list":
        if args.json:
            print(json.dumps({str(k): v for k, v in tables.items()}, indent=1))
            return 0
        names = list(next(iter(tables.values())))
        print(f"{'parameter':<16} " + " ".join(f"{'v' + str(s):>10}" for s in ids))
        for name in names:
            print(f"{name:<16} " + " ".join(f"{tables[s].get(name, math.nan):>10.4g}" for s in ids))
        return 0
    from heliform.param_table import default_values

    defaults = default_values()
    print(f"{'parameter':<16} {'default':>10} " + " ".join(f"{'v' + str(s):>10}" for s in ids))
    differing = 0
    for name, default in defaults.items():
        values = [tables[s].get(name, math.nan) for s in ids]
        if any(v != values[0] for v in values) or any(abs(v - default) > 1e-6 * max(1.0, abs(default)) for v in values):
            differing += 1
            print(f"{name:<16} {default:>10.4g} " + " ".join(f"{v:>10.4g}" for v in values))
    if not differing:
        print("(every vehicle has the default value of every parameter)")
    return 0


# -- the web view ---------------------------------------------------------------------------------
def _web_live(gs: GroundStation, source: str, args: argparse.Namespace) -> int:
    from gcs_tools.web.server import LiveSource

    return _serve(LiveSource(gs, source, args.rate), args, f"live, MAVLink on {source}")


def _web_replay(args: argparse.Namespace) -> int:
    from gcs_tools.web.replay import ReplayError, load_replay
    from gcs_tools.web.server import ReplaySource

    try:
        replay = load_replay(args.replay)
    except ReplayError as exc:
        print(f"heli-gcs web: --replay {exc}", file=sys.stderr)
        return EXIT_USAGE
    what = (f"replay of {args.replay} ({replay.kind}, link time {replay.t_start_s:.1f}..{replay.t_end_s:.1f} s, "
            f"{len(replay.followers)} followers)")
    return _serve(ReplaySource(replay), args, what)


def _serve(source, args: argparse.Namespace, what: str) -> int:
    """Serve the page over ``source`` until Ctrl-C or SIGTERM."""
    import signal

    from gcs_tools.web.server import WebView

    try:
        view = WebView(source, args.port, verbose=args.verbose)
    except OSError as exc:
        print(f"heli-gcs web: cannot serve on 127.0.0.1:{args.port}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE

    def interrupt(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    print(f"heli-gcs web: serving {view.url} ({what}); Ctrl-C to stop", flush=True)
    try:
        view.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        view.httpd.server_close()
    return 0


# -- plots --------------------------------------------------------------------------------------------
def _plot(args: argparse.Namespace) -> int:
    run: Path = args.run
    npz = run if run.suffix == ".npz" else run / "timeseries.npz"
    if not npz.exists():
        print(f"heli-gcs: {npz}: no timeseries.npz (record a run with heli-fleet sim --out DIR)", file=sys.stderr)
        return EXIT_USAGE
    try:
        from gcs_tools.sim.plots import plot_run
    except ImportError as exc:
        print(f"heli-gcs: plots need matplotlib (pip install 'heliform[plots]'): {exc}", file=sys.stderr)
        return EXIT_USAGE
    out = args.out or npz.parent
    out.mkdir(parents=True, exist_ok=True)
    try:
        figures = plot_run(npz, out, npz.parent.name)
    except ImportError as exc:
        print(f"heli-gcs: plots need matplotlib (pip install 'heliform[plots]'): {exc}", file=sys.stderr)
        return EXIT_USAGE
    for path in figures:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

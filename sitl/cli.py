"""Command line of ``heli-sitl``, the plant.

Subcommands:

- ``trim [--airframe NAME_OR_PATH] [--json]``: the hover trim of an airframe (theory 2.6);
- ``serve --config FLEET.toml [--duration S] [--start scenario|ground] [--record FILE]
  [--record-every K] [--summary FILE] [--connect-timeout S]``: the world (:mod:`sitl.world`),
  one process simulating the whole fleet, one MAVLink HIL link per participant. It prints one JSON
  summary line on stdout (or writes it to ``--summary``) and exits 0 when the run ended as
  asked (duration reached, SIGINT or SIGTERM), 1 when it failed (a participant did not connect
  or did not answer with ``on_timeout = "fail"``, a port was taken).

A bad airframe or fleet file prints its :class:`heliform.config.ConfigError` (``file:line: field:
problem``) and exits 2.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import traceback
from pathlib import Path

from heliform.airframe import load_airframe
from heliform.config import ConfigError
from heliform.fleet import load_fleet
from heliform.link.endpoints import SerialEndpoint, parse_serial_endpoint
from sitl.trim import hover_trim
from sitl.world import START_MODES, World
from sitl.world_connect import CONNECT_STALL_S

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="heli-sitl", description="6-DOF helicopter plant (software in the loop)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    trim = sub.add_parser("trim", help="hover trim of an airframe (theory section 2.6)")
    trim.add_argument(
        "--airframe", default="xcell60", help="shipped airframe name or TOML path (default xcell60)"
    )
    trim.add_argument("--json", action="store_true", help="print one JSON object")
    serve = sub.add_parser("serve", help="run the world: the fleet's plant behind one MAVLink HIL link per vehicle")
    serve.add_argument("--config", required=True, help="fleet file (FLEET.toml)")
    serve.add_argument("--duration", type=_positive, default=None,
                       help="simulated seconds to run (default: until SIGINT or SIGTERM)")
    serve.add_argument("--start", choices=START_MODES, default="scenario",
                       help="scenario: airborne at the scenario's initial conditions (default); "
                            "ground: every vehicle idle on the ground")
    serve.add_argument("--record", metavar="FILE", help="write t, x, u, on_ground to this .npz file")
    serve.add_argument("--record-every", type=int, default=1, metavar="K",
                       help="record every K-th plant sample (default 1)")
    serve.add_argument("--summary", metavar="FILE", help="write the JSON summary here instead of stdout")
    serve.add_argument("--vehicle-link", action="append", default=[], metavar="ID=serial:DEVICE:BAUD",
                       help="serve vehicle ID over a serial line instead of its TCP/UDP port (repeatable)")
    serve.add_argument("--connect-timeout", type=_positive, default=CONNECT_STALL_S, metavar="S",
                       help="give up waiting for the participants to connect after S wall seconds in which "
                            f"none connected (default {CONNECT_STALL_S:g}; each one that connects restarts it)")
    serve.add_argument("--gate", action="store_true",
                       help="lockstep: hold before t = 0, then run only as far as a ground station lets it "
                            "(the mission gate, docs/missions.md); ignored in real time")
    return parser


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0.0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text}: must be a positive number")
    return value


def _trim(args: argparse.Namespace) -> int:
    try:
        airframe = load_airframe(args.airframe)
    except ConfigError as exc:
        print(f"heli-sitl: {exc}", file=sys.stderr)
        return 2
    trim = hover_trim(airframe)
    values = trim.as_dict()
    if args.json:
        print(json.dumps(values))
        return 0
    rows = [
        ("T_M", values["T_M_N"], "N", ""),
        ("T_T", values["T_T_N"], "N", ""),
        ("a", values["a_rad"], "rad", f"{math.degrees(values['a_rad']):.3f} deg"),
        ("b", values["b_rad"], "rad", f"{math.degrees(values['b_rad']):.3f} deg"),
        ("phi", values["phi_rad"], "rad", f"{math.degrees(values['phi_rad']):.3f} deg"),
        ("theta", values["theta_rad"], "rad", f"{math.degrees(values['theta_rad']):.3f} deg"),
        ("residual", values["residual"], "", ""),
    ]
    print(f"hover trim of {airframe.name} (psi = 0)")
    for name, value, unit, extra in rows:
        print(f"  {name:<9}{value:>14.6g} {unit:<4}{extra}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``heli-sitl``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; ``sys.argv[1:]`` when None.

    Returns
    -------
    int
        Exit status: 0 on success, 2 on a usage or configuration error.
    """
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.command == "trim":
        return _trim(args)
    return _serve(args)


def _vehicle_links(specs: list[str]) -> dict[int, SerialEndpoint]:
    """``ID=serial:DEVICE:BAUD`` options -> {system id: endpoint}; ValueError naming the bad one."""
    links: dict[int, SerialEndpoint] = {}
    for spec in specs:
        ident, sep, endpoint = spec.partition("=")
        if not sep or not ident.strip().isdigit():
            raise ValueError(f"--vehicle-link {spec!r}: expected ID=serial:DEVICE:BAUD "
                             "(e.g. 1=serial:/dev/ttyUSB0:2000000)")
        if int(ident) in links:
            raise ValueError(f"--vehicle-link {spec!r}: vehicle {int(ident)} given twice")
        links[int(ident)] = parse_serial_endpoint(endpoint)
    return links


def _serve(args: argparse.Namespace) -> int:
    if args.record_every < 1:
        print("heli-sitl: --record-every must be >= 1", file=sys.stderr)
        return 2
    try:
        serial_links = _vehicle_links(args.vehicle_link)
        fleet = load_fleet(args.config)
        priority = fleet.request_scheduling()
        world = World(fleet, args.start, connect_timeout_s=args.connect_timeout,
                      record_every=args.record_every if args.record else 0, serial_links=serial_links,
                      gate=args.gate)
        if args.record:
            world.stream_record(args.record)  # a killed world keeps all but its last simulated second
    except (ConfigError, ValueError) as exc:
        print(f"heli-sitl: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"heli-sitl: {args.config}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if priority:
        world.log(priority)
    try:
        world.open()
    except OSError as exc:
        print(f"heli-sitl: {exc.strerror or exc}", file=sys.stderr, flush=True)
        return 1

    def on_signal(signum: int, _frame: object) -> None:
        world.log(f"{signal.Signals(signum).name}: stopping after this step")
        world.stop()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = world.run(args.duration)
    except Exception:  # an internal error: say where, and still leave a summary and the record
        traceback.print_exc()
        summary = world.summary()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        world.close()
        if args.record:
            world.save_record(args.record)
        sys.stderr.flush()
    line = json.dumps(summary)
    if args.summary:
        Path(args.summary).write_text(line + "\n", encoding="utf-8")
    else:
        print(line, flush=True)
    return world.exit_code


if __name__ == "__main__":
    sys.exit(main())

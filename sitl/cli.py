"""Command line of ``heli-sitl``, the plant.

Subcommands:

- ``trim [--airframe NAME_OR_PATH] [--json]``: the hover trim of an airframe (theory 2.6);
- ``serve``: the world service (issue 4), not built yet: says so and exits 2.

A bad airframe file prints its :class:`heliform.config.ConfigError` (``file:line: field: problem``)
and exits 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from heliform.airframe import load_airframe
from heliform.config import ConfigError
from sitl.trim import hover_trim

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
    sub.add_parser("serve", help="run the world service (not built yet)")
    return parser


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
    print(
        "heli-sitl: the world service is not built yet (see issue 4); "
        "run the plant in-process with sitl.fleet.FleetPlant",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    sys.exit(main())

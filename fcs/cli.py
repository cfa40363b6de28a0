"""Command line of ``heli-fcs``: one follower's flight controller, or the fleet's virtual leader.

``heli-fcs --config FLEET.toml --id I [--autostart formation] [--duration S]``
``heli-fcs --config FLEET.toml --leader``
"""

from __future__ import annotations

import argparse
import sys

from heliform.config import ConfigError
from heliform.fleet import load_fleet

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``heli-fcs``."""
    parser = argparse.ArgumentParser(prog="heli-fcs", description="heliform flight controller (one vehicle)")
    parser.add_argument("--config", required=True, help="fleet file (FLEET.toml)")
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--id", type=int, help="follower system id, 1..n")
    who.add_argument("--leader", action="store_true", help="run the fleet's virtual leader")
    parser.add_argument("--autostart", choices=("formation",), help="start armed in FORMATION (airborne scenarios)")
    parser.add_argument("--duration", type=float, help="stop after this much link time, s")
    parser.add_argument("--connect-timeout", type=float, default=60.0, help="wall seconds to wait for the world")
    args = parser.parse_args(argv)
    try:
        fleet = load_fleet(args.config)
        if args.leader:
            from fcs.leader import LeaderService

            node = LeaderService(fleet)
        else:
            from fcs.service import VehicleService

            node = VehicleService(fleet, args.id, autostart=args.autostart)
    except (ConfigError, ValueError) as exc:
        print(f"heli-fcs: {exc}", file=sys.stderr)
        return 2
    return node.run(duration_s=args.duration, connect_timeout_s=args.connect_timeout)


if __name__ == "__main__":
    sys.exit(main())

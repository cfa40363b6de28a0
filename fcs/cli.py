"""Command line of ``heli-fcs``: one follower's flight controller, or the fleet's virtual leader.

``heli-fcs --config FLEET.toml --id I [--autostart formation] [--duration S] [--plant ENDPOINT]``
``heli-fcs --config FLEET.toml --leader``

``--plant tcp:HOST:PORT | udp:HOST:PORT | serial:DEVICE:BAUD`` replaces the fleet's plant
port (hardware in the loop over a serial line). A serial line is checked against the link
budget (:mod:`heliform.link_budget`) before anything starts: one too slow for the configured
rates is refused with the numbers (exit 2).
"""

from __future__ import annotations

import argparse
import sys

from heliform.config import ConfigError
from heliform.fleet import load_fleet
from heliform.link_budget import check_budget, fleet_link_budget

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
    parser.add_argument("--plant", metavar="ENDPOINT",
                        help="plant link instead of the fleet's port: tcp:HOST:PORT, udp:HOST:PORT, serial:DEVICE:BAUD")
    args = parser.parse_args(argv)
    try:
        fleet = load_fleet(args.config)
        priority = fleet.request_scheduling()  # before the Zenoh session starts its threads
        if args.leader:
            from fcs.leader import LeaderService

            if args.plant:
                raise ValueError("--plant: the virtual leader has no helicopter; it keeps the fleet's port")
            node = LeaderService(fleet)
        else:
            from fcs.plant_link import plant_link_from_endpoint
            from fcs.service import VehicleService

            plant = None
            if args.plant:
                plant = plant_link_from_endpoint(args.plant, args.id, fleet.scenario.nominal)
                if plant.serial is not None:
                    load = check_budget(fleet_link_budget(fleet), plant.serial)
                    print(f"heli-fcs: {plant.serial}: HIL traffic {100 * load:.0f} % of the line", file=sys.stderr)
            node = VehicleService(fleet, args.id, autostart=args.autostart, plant=plant)
    except (ConfigError, ValueError) as exc:
        print(f"heli-fcs: {exc}", file=sys.stderr)
        return 2
    if priority:
        node.log(priority)
    return node.run(duration_s=args.duration, connect_timeout_s=args.connect_timeout)


if __name__ == "__main__":
    sys.exit(main())

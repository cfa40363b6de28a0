"""Command line of ``heli-fcs``: one follower's flight controller, or the fleet's virtual leader.

``heli-fcs --config FLEET.toml --id I [--autostart formation] [--duration S] [--plant ENDPOINT]``
``heli-fcs --config FLEET.toml --leader``
``heli-fcs --config FLEET.toml --id 1,2,3 | --id 1-4 [--leader]``: several nodes in one process
(:mod:`fcs.host`; each is still a whole vehicle with its own links and system id)

``--state-source truth|ekf`` chooses what the followers fly on: ``ODOMETRY`` or the onboard estimator
fed by ``HIL_SENSOR``/``HIL_GPS`` (:mod:`fcs.plant_sensing`; default ``ekf`` for a scenario with sensors).

``--audit-dir DIR`` keeps each follower's audit log (:mod:`fcs.audit`) in ``DIR/vehicle_<id>.jsonl``
(the fleet launcher gives ``<out>/audit``).

``--plant tcp:HOST:PORT | udp:HOST:PORT | serial:DEVICE:BAUD`` replaces the fleet's plant
port (hardware in the loop over a serial line). A serial line is checked against the link
budget (:mod:`heliform.link_budget`) before anything starts: one too slow for the configured
rates is refused with the numbers (exit 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from heliform.config import ConfigError
from heliform.fleet import load_fleet
from heliform.link_budget import check_budget, fleet_link_budget

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``heli-fcs``."""
    parser = argparse.ArgumentParser(
        prog="heli-fcs", description="heliform flight controller (one vehicle, or several in one process)")
    parser.add_argument("--config", required=True, help="fleet file (FLEET.toml)")
    parser.add_argument("--id", help="follower system id 1..n; several in one process: I,J,... or I-J")
    parser.add_argument("--leader", action="store_true", help="run the fleet's virtual leader (alone, or with --id)")
    parser.add_argument("--autostart", choices=("formation",), help="start armed in FORMATION (airborne scenarios)")
    parser.add_argument("--duration", type=float, help="stop after this much link time, s")
    parser.add_argument("--connect-timeout", type=float, default=60.0, help="wall seconds to wait for the world")
    parser.add_argument("--plant", metavar="ENDPOINT",
                        help="plant link instead of the fleet's port: tcp:HOST:PORT, udp:HOST:PORT, serial:DEVICE:BAUD")
    parser.add_argument("--state-source", choices=("truth", "ekf"),
                        help="what the controllers fly on: ODOMETRY (truth) or the onboard estimator on HIL_SENSOR/"
                             "HIL_GPS (ekf); default: ekf when the scenario's [sensors] profile is not truth")
    parser.add_argument("--audit-dir", metavar="DIR", help="keep the audit logs in DIR/vehicle_<id>.jsonl")
    args = parser.parse_args(argv)
    if args.id is None and not args.leader:
        parser.error("give --id I (or a list of followers), --leader, or both")
    try:
        fleet = load_fleet(args.config)
        ids = _follower_ids(args, fleet)
        priority = fleet.request_scheduling()  # before the Zenoh session starts its threads
        session, nodes = _nodes(args, fleet, ids)
    except (ConfigError, ValueError) as exc:
        print(f"heli-fcs: {exc}", file=sys.stderr)
        return 2
    from fcs.host import NodeHost

    if priority:
        nodes[0].log(priority)
    try:
        host = NodeHost(nodes)
        return host.run(duration_s=args.duration, connect_timeout_s=args.connect_timeout)
    finally:
        if session is not None:
            session.close()


def _follower_ids(args: argparse.Namespace, fleet) -> list[int]:
    """The followers of ``--id``, checked against the fleet and ``--plant``."""
    from fcs.host import parse_ids

    ids = parse_ids(args.id) if args.id is not None else []
    if not all(1 <= i <= fleet.n for i in ids):
        raise ValueError(f"--id {args.id}: the fleet has followers 1..{fleet.n}")
    if len(ids) + args.leader > 1 and fleet.clock != "lockstep":
        raise ValueError("several vehicles in one process need the lockstep clock: in real time one vehicle's "
                         "wait for its neighbours would hold up the others (docs/architecture.md)")
    if args.plant:
        if args.leader:
            raise ValueError("--plant: the virtual leader has no helicopter; it keeps the fleet's port")
        if len(ids) > 1:
            raise ValueError(f"--plant: one endpoint, but --id {args.id} names {len(ids)} vehicles")
    return ids


def _nodes(args: argparse.Namespace, fleet, ids: list[int]) -> tuple:
    """(shared Zenoh session or None, the nodes this process serves: the leader first if asked for).

    Several nodes share one Zenoh session (:func:`fcs.shared_session.open_shared_session`) unless
    the fleet's access control gives each its own credentials."""
    from fcs.shared_session import open_shared_session

    session = open_shared_session(fleet) if len(ids) + args.leader > 1 else None
    nodes = []
    if args.leader:
        from fcs.leader import LeaderService

        nodes.append(LeaderService(fleet, session=session))
    if ids:
        from fcs.plant_link import plant_link_from_endpoint
        from fcs.service import VehicleService

        plant = None
        if args.plant:
            plant = plant_link_from_endpoint(args.plant, ids[0], fleet.scenario.nominal)
            if plant.serial is not None:
                load = check_budget(fleet_link_budget(fleet), plant.serial)
                print(f"heli-fcs: {plant.serial}: HIL traffic {100 * load:.0f} % of the line", file=sys.stderr)
        audit = Path(args.audit_dir) if args.audit_dir else None
        nodes.extend(VehicleService(fleet, i, autostart=args.autostart, plant=plant, session=session,
                                    audit_path=audit / f"vehicle_{i}.jsonl" if audit else None,
                                    state_source=args.state_source) for i in ids)
    if len(nodes) > 1 and fleet.share_plant_connection:
        from fcs.plant_link import share_connection

        share_connection([node.plant for node in nodes])
    return session, nodes


if __name__ == "__main__":
    sys.exit(main())

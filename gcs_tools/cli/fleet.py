"""Command line of ``heli-fleet``: run fleets in one process, as processes, or as containers.

``heli-fleet sim --scenario NAME --out DIR [--controller fmnndo|no-observer|no-nn|pid]
[--duration S] [--seed N] [--sensors truth|rtk|standard]`` flies a scenario with leader, followers and plant
in one process and writes ``DIR/report.json``, ``DIR/report.html``, ``DIR/timeseries.npz`` and PNG plots.

``heli-fleet up --scenario NAME --out DIR [...]`` flies it as separate processes and writes a run
record (:mod:`gcs_tools.fleet.run_record`); ``heli-fleet up --vehicles N`` keeps an idle fleet up for a
ground station.

``heli-fleet up --mission FILE [--scenario NAME] [--vehicles N]`` starts the fleet on the ground
and flies the mission script from a ground station (:mod:`gcs_tools.missions.flight`);
``heli-fleet demo [--out DIR]`` does that with the shipped demo fleet and mission.

``heli-fleet secure DIR --fleet FLEET.toml [--apply]`` writes a fleet's Zenoh credentials, CA and
router certificate (:mod:`gcs_tools.fleet.secure`, ``docs/security.md``); ``heli-fleet up --secure``
flies a generated fleet with them.

``heli-fleet campaign FILE.toml --out DIR [--workers N | --scheduler tcp://HOST:8786 | --local-cluster N]``
flies many in-process runs, resumably, and summarizes them (:mod:`gcs_tools.cli.campaign`).

``heli-fleet warmup`` compiles every numba kernel once (:mod:`gcs_tools.fleet.warmup`), as a
fleet launch also does first.

``heli-fleet compose --vehicles N [--realtime] [--stack] [--out FILE]`` writes a docker compose
deployment of an idle fleet (:mod:`gcs_tools.fleet.compose`, ``docs/deploy.md``); ``--stack``: for
``docker stack deploy`` on a swarm.
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
from pathlib import Path

from gcs_tools.cli import campaign as campaign_cli
from gcs_tools.cli.gcs import PORT_OFFSET_MAX
from gcs_tools.fleet.compose import MAX_VEHICLES
from heliform.config import ConfigError
from heliform.controller import VARIANTS
from heliform.scenario import available_scenarios, load_scenario
from heliform.sensor_profiles import available_sensor_profiles

__all__ = ["main"]


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _integer(low: int, high: int):
    """An argparse type: an integer in low..high."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{value}: must be {low}..{high}")
        return value
    return parse


def _speed(text: str) -> str:
    """``--speed``: ``max`` or a number > 0 (kept as text; :func:`_positive` reads it)."""
    if text != "max":
        _positive(text)
    return text


VEHICLES = _integer(1, MAX_VEHICLES)  # the launcher's idle fleets and compose files carry 1..64 followers
PORT_OFFSET = _integer(0, PORT_OFFSET_MAX)  # every standard port shifted stays within 65535
PER_PROCESS = _integer(1, MAX_VEHICLES)


def _writable(out: Path) -> str | None:
    """Why ``out`` (a run directory) cannot be written, or None: made if missing, then a file tried in it."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".heli-fleet-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="heli-fleet", description="Run heliform fleets.")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("sim", help="fly a scenario in one process (plant + leader + followers)")
    sim.add_argument("--scenario", required=True,
                     help=f"shipped scenario ({', '.join(available_scenarios())}) or a TOML file")
    sim.add_argument("--out", required=True, type=Path, help="run directory to write")
    sim.add_argument("--controller", default="fmnndo", choices=VARIANTS)
    sim.add_argument("--duration", type=_positive, help="simulated seconds (default: the scenario's)")
    sim.add_argument("--seed", type=int, help="seed of the stochastic disturbances (default: the scenario's)")
    sim.add_argument("--sensors", choices=available_sensor_profiles(),
                     help="sensor profile the followers fly on (default: the scenario's [sensors] profile, truth)")
    sim.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    up = sub.add_parser("up", help="start a SITL fleet as separate processes (router, world, leader, heli-fcs)")
    up.add_argument("--scenario", help="fly this scenario (shipped name or TOML file)")
    up.add_argument("--fleet", type=Path, help="use this fleet file instead of generating one")
    up.add_argument("--out", type=Path, default=Path("runs/up"), help="run directory")
    up.add_argument("--vehicles", type=VEHICLES,
                    help=f"number of followers, 1..{MAX_VEHICLES} (must match the scenario; idle fleet: default 4)")
    up.add_argument("--duration", type=_positive,
                    help="simulated s (default: the scenario's); idle fleet: wall s (default: until Ctrl-C)")
    up.add_argument("--speed", default="max", type=_speed,
                    help="lockstep pacing: X times real time, or max (scenario default; an idle fleet runs at 1)")
    up.add_argument("--realtime", action="store_true", help="paced by the wall clock, never waiting")
    up.add_argument("--seed", type=int)
    up.add_argument("--port-offset", type=PORT_OFFSET, default=0,
                    help=f"shift every standard port by this much, 0..{PORT_OFFSET_MAX}")
    up.add_argument("--no-plots", action="store_true", help="skip the PNG figures of a scenario run")
    up.add_argument("--vehicles-per-process", type=PER_PROCESS, default=1, metavar="K",
                    help="followers per heli-fcs process (default 1: one per vehicle; lockstep only)")
    up.add_argument("--secure", action="store_true",
                    help="the default for a generated fleet file: Zenoh with authentication, access control and "
                         "TLS, secrets in OUT/zenoh-secure (docs/security.md)")
    up.add_argument("--insecure", action="store_true",
                    help="Zenoh without authentication, access control or TLS (a warning says so)")
    up.add_argument("--mission", type=Path,
                    help="fly this mission script (TOML) from a ground station, the fleet starting on the ground")
    compose = sub.add_parser("compose", help="write a docker compose file for a fleet (docs/deploy.md)")
    compose.add_argument("--vehicles", type=VEHICLES, required=True, help="number of followers, 1..64")
    compose.add_argument("--realtime", action="store_true", help="paced by the wall clock instead of lockstep at 1x")
    compose.add_argument("--out", type=Path, default=Path("compose.yaml"),
                         help="compose file to write (default compose.yaml); its fleet/ folder goes beside it")
    compose.add_argument("--secure", action="store_true",
                         help="Zenoh with authentication, access control and TLS (fleet/zenoh-secure; "
                              "docs/security.md)")
    compose.add_argument("--stack", action="store_true",
                         help="for docker stack deploy on a swarm: overlay network, configs, placement by node label")
    compose.add_argument("--build-context", default="auto",
                         help="the repository relative to the compose file, for build: (default: found when run "
                              "from a checkout; 'none': image only)")
    keygen = sub.add_parser("keygen", help="write a fresh MAVLink signing key file (mode 0600) for [gcs] "
                                           "signing_key_file and heli-gcs --key")
    keygen.add_argument("file", type=Path)
    secure = sub.add_parser("secure", help="write a fleet's Zenoh credentials, CA and router certificate (mode 0600) "
                                           "for [zenoh.security] (docs/security.md)")
    secure.add_argument("dir", type=Path, help="folder to write (must not hold the files yet)")
    secure.add_argument("--fleet", type=Path, required=True, help="the fleet file (followers, leader, router hosts)")
    secure.add_argument("--no-tls", action="store_true", help="credentials only: no CA, no router certificate")
    secure.add_argument("--no-acl", action="store_true", help="authentication without access control")
    secure.add_argument("--apply", action="store_true",
                        help="write the lines into the fleet file (its [zenoh] endpoints become tls/) instead of "
                             "printing them")
    demo_text = ("a 4-follower fleet flies the demo mission: take off, wedge, leader path in gusty wind, line, land; "
                 "then the report")
    demo = sub.add_parser("demo", help=demo_text, description=f"The demo: {demo_text} (docs/missions.md).")
    demo.add_argument("--out", type=Path, default=Path("runs/demo"), help="run directory (default runs/demo)")
    demo.add_argument("--speed", default="max", type=_speed,
                      help="lockstep pacing: X times real time, or max (default)")
    demo.add_argument("--port-offset", type=PORT_OFFSET, default=0,
                      help=f"shift every standard port by this much, 0..{PORT_OFFSET_MAX}")
    demo.add_argument("--vehicles-per-process", type=PER_PROCESS, default=1, metavar="K",
                      help="followers per heli-fcs process (default 1: one process per vehicle)")
    demo.add_argument("--insecure", action="store_true",
                      help="Zenoh without authentication, access control or TLS (default: secured, secrets in "
                           "OUT/zenoh-secure)")
    sub.add_parser("warmup", help="compile every numba kernel once (a first run; a fleet launch also does it)")
    campaign_cli.add_parser(sub)
    return parser


def _sim(args: argparse.Namespace) -> int:
    from gcs_tools.fleet.run_record import copy_scenario
    from gcs_tools.sim.html_report import write_html
    from gcs_tools.sim.inprocess import run_inprocess
    from gcs_tools.sim.metrics import compute_metrics
    from gcs_tools.sim.progress import ProgressBar
    from gcs_tools.sim.report import build_report, write_timeseries
    from heliform.atomic import write_json_atomic

    scenario = load_scenario(args.scenario)
    duration = args.duration or scenario.duration_s
    progress = None if args.quiet else ProgressBar(f"{scenario.name}/{args.controller}", duration)
    rec = run_inprocess(scenario, args.controller, duration_s=duration, seed=args.seed, progress=progress,
                        sensors=args.sensors)
    observers = args.controller != "pid"
    metrics = compute_metrics(rec, observers=observers)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    extra: dict = {"plots": [], "config": copy_scenario(scenario, out), "sensors": rec.info["sensors"]}
    report = build_report(scenario.name, args.controller, "inprocess", rec, metrics, extra)
    write_json_atomic(out / "report.json", report)  # first: a disk that fills up later keeps the metrics
    try:
        write_timeseries(out / "timeseries.npz", rec, observers)
    except OSError:  # a full disk: no half-written time series left to be taken for a whole one
        (out / "timeseries.npz").unlink(missing_ok=True)
        raise
    if not args.no_plots:
        try:
            from gcs_tools.sim.plots import plot_run

            figures = plot_run(out / "timeseries.npz", out, f"{scenario.name} / {args.controller}")
            extra["plots"] = [p.name for p in figures]
        except ImportError as exc:
            extra["plots_skipped"] = f"matplotlib not installed ({exc}); pip install 'heliform[plots]'"
    report = build_report(scenario.name, args.controller, "inprocess", rec, metrics, extra)
    write_json_atomic(out / "report.json", report)
    write_html(report, out)
    m = metrics
    def fmt(x: float | None, unit: str, missing: str = "never") -> str:
        return missing if x is None else f"{x:.3g} {unit}"
    print(f"{scenario.name} / {args.controller}: {report['vehicles']} followers, {report['duration_s']:.1f} s "
          f"simulated in {rec.wall_s:.2f} s ({report['real_time_factor']:.1f}x real time)")
    print(f"  max formation error after 15 s: {fmt(m['formation_error_max_after_15s_m'], 'm', 'n/a (shorter run)')}, "
          f"time to 0.1 m: {fmt(m['time_to_0p1m_s'], 's')}, to 0.02 m: {fmt(m['time_to_0p02m_s'], 's')}")
    print(f"  report: {out / 'report.json'}")
    return 0


def _up(args: argparse.Namespace) -> int:
    from gcs_tools.fleet.run_record import recorder_endpoint
    from gcs_tools.fleet.up import prepare_fleet_file, run_fleet
    from gcs_tools.sim.progress import ProgressBar
    from heliform.fleet import load_fleet

    out: Path = args.out
    if args.secure and args.insecure:
        print("heli-fleet up: --secure and --insecure contradict each other", file=sys.stderr)
        return 2
    if args.secure and args.fleet is not None:
        print("heli-fleet up: --secure applies to the fleet file it generates; for yours run "
              "heli-fleet secure DIR --fleet FILE --apply", file=sys.stderr)
        return 2
    secure = not args.insecure
    if args.mission is not None:
        return _mission(args.mission, args.scenario, args.vehicles, out, args.speed, args.realtime, args.seed,
                        args.port_offset, secure, args.vehicles_per_process)
    if args.fleet is None and args.scenario is None:  # an idle fleet, for a ground station to command
        from gcs_tools.fleet.up import idle_scenario, run_idle

        n = args.vehicles or 4
        scenario_path = idle_scenario(out / f"idle{n}.toml", n)
        speed = 1.0 if args.speed == "max" else _positive(args.speed)
        fleet_path = prepare_fleet_file(out, str(scenario_path.resolve()), "realtime" if args.realtime else "lockstep",
                                        speed, args.seed, args.port_offset, secure, args.vehicles_per_process)
        _warn_unsecured(fleet_path)
        report = run_idle(fleet_path, out, args.duration, recorder_endpoint(args.port_offset))
        print(f"fleet stopped ({report['ended_by']}); report: {out / 'report.html'}")
        return 0 if not report["ended_by"].startswith(("process failed", "start-up failed")) else 1
    if args.fleet is not None:
        fleet_path = args.fleet
    else:
        scenario = args.scenario
        if scenario.endswith(".toml"):
            scenario = str(Path(scenario).resolve())
        speed = 0.0 if args.speed == "max" else _positive(args.speed)
        fleet_path = prepare_fleet_file(out, scenario, "realtime" if args.realtime else "lockstep", speed,
                                        args.seed, args.port_offset, secure, args.vehicles_per_process)
    fleet = load_fleet(fleet_path)
    _warn_unsecured(fleet_path)
    if args.vehicles is not None and args.vehicles != fleet.n:
        print(f"heli-fleet up: scenario {fleet.scenario.name!r} has {fleet.n} followers, not {args.vehicles}",
              file=sys.stderr)
        return 2
    duration = args.duration or fleet.scenario.duration_s
    bar = ProgressBar(f"{fleet.scenario.name}/{fleet.clock}", duration)
    telemetry, skipped = recorder_endpoint(args.port_offset), None
    if telemetry not in fleet.gcs_endpoints:
        telemetry, skipped = None, f"not recorded: the fleet file's [gcs] endpoints do not list {telemetry}"
    report = run_fleet(fleet_path, out, duration, progress=bar, telemetry=telemetry, telemetry_skipped=skipped,
                       plots=not args.no_plots)
    m = report.get("metrics", {})
    print(f"{report['scenario']} / {report['mode']}: {report['vehicles']} followers, ended by {report['ended_by']}, "
          f"real-time factor {report.get('real_time_factor')}")
    if m:
        print(f"  max formation error after 15 s: {m.get('formation_error_max_after_15s_m')}, "
              f"time to 0.1 m: {m.get('time_to_0p1m_s')}")
    print(f"  report: {out / 'report.html'} (and report.json, tlogs/, logs/)")
    if report["ended_by"].startswith("interrupted"):
        return 130
    return 0 if report["ended_by"] == "duration" else 1


def _warn_unsecured(fleet_path: Path) -> None:
    """A warning at start for a fleet whose Zenoh traffic nobody authenticates (docs/security.md)."""
    from heliform.fleet import load_fleet

    if load_fleet(fleet_path).zenoh_security is None:
        print(f"heli-fleet: warning: {fleet_path} has no [zenoh.security]: any local process may publish neighbour "
              "and leader states (heli-fleet secure DIR --fleet FILE --apply secures it; docs/security.md)",
              file=sys.stderr, flush=True)


def _mission(mission_path: Path, scenario: str | None, vehicles: int | None, out: Path, speed: str,
             realtime: bool, seed: int | None, port_offset: int, secure: bool = True,
             vehicles_per_process: int = 1) -> int:
    """Start a fleet on the ground and fly a mission script from a ground station; 0 when it completed."""
    from gcs_tools.fleet.run_record import recorder_endpoint
    from gcs_tools.fleet.up import idle_scenario, prepare_fleet_file
    from gcs_tools.missions.flight import run_mission_fleet
    from gcs_tools.missions.script import load_mission
    from heliform.fleet import load_fleet

    mission = load_mission(mission_path)
    n = vehicles or mission.followers or 4
    if scenario is None:
        scenario = str(idle_scenario(out / f"idle{n}.toml", n).resolve())
    elif scenario.endswith(".toml"):
        scenario = str(Path(scenario).resolve())
    pacing = 0.0 if speed == "max" else _positive(speed)
    fleet_path = prepare_fleet_file(out, scenario, "realtime" if realtime else "lockstep", pacing, seed, port_offset,
                                    secure, vehicles_per_process)
    fleet = load_fleet(fleet_path)
    _warn_unsecured(fleet_path)
    for wanted, what in ((vehicles, "--vehicles"), (mission.followers, f"mission {mission.name!r}")):
        if wanted is not None and wanted != fleet.n:
            print(f"heli-fleet up: scenario {fleet.scenario.name!r} has {fleet.n} followers; {what} wants {wanted}",
                  file=sys.stderr)
            return 2
    print(f"mission {mission.name!r}: {mission.description}" if mission.description else f"mission {mission.name!r}")
    report = run_mission_fleet(fleet_path, out, mission, recorder_endpoint(port_offset))
    m = report.get("metrics") or {}
    print(f"{mission.name}: {report['ended_by']}; {m.get('mission_steps_ok', '0/' + str(len(mission.steps)))} steps, "
          f"{report.get('duration_s') or 0:.1f} s simulated in {report['wall_s']:.1f} s")
    errors = [f"{m[key]} m {what}" for key, what in (
        ("formation_error_max_during_leader_path_m", "at worst while the leader flew its path"),
        ("formation_error_final_m", "at the end of the formation flight")) if m.get(key) is not None]
    if errors:
        print(f"  formation error: {', '.join(errors)}")
    print(f"  report: {out / 'report.html'} (and report.json, tlogs/, logs/)")
    if report["ended_by"].startswith("interrupted"):
        return 130
    return 0 if report["ended_by"] == "mission complete" else 1


def _keygen(path: Path) -> int:
    from heliform.signing import write_signing_key

    try:
        write_signing_key(path)
    except FileExistsError:
        print(f"heli-fleet keygen: {path} exists; not overwritten", file=sys.stderr)
        return 2
    print(f"wrote a signing key to {path} (mode 0600); set [gcs] signing_key_file to it and give heli-gcs --key")
    return 0


def _secure(args: argparse.Namespace) -> int:
    from gcs_tools.fleet.secure import secure_fleet

    try:
        written, lines = secure_fleet(args.fleet, args.dir, tls=not args.no_tls, acl=not args.no_acl,
                                      apply=args.apply)
    except FileExistsError as exc:
        print(f"heli-fleet secure: {exc}", file=sys.stderr)
        return 2
    except (ValueError, ImportError) as exc:
        print(f"heli-fleet secure: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} files to {args.dir} (mode 0600): {', '.join(p.name for p in written)}")
    print("  the router needs users.txt, router.cred" + (", router.pem, router.key" if not args.no_tls else "")
          + "; every other process its <user>.cred" + (" and ca.pem" if not args.no_tls else ""))
    if args.apply:
        print(f"updated {args.fleet}:")
    else:
        print(f"add to {args.fleet}:")
    print("\n".join(f"    {line}" if line else "" for line in lines.rstrip("\n").split("\n")))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from gcs_tools.missions.script import shipped_mission

    fleet = shipped_mission("demo").with_name("demo_fleet.toml")
    return _mission(shipped_mission("demo"), str(fleet), None, args.out, args.speed, False, None, args.port_offset,
                    secure=not args.insecure, vehicles_per_process=args.vehicles_per_process)


def _compose(args: argparse.Namespace) -> int:
    from gcs_tools.fleet.compose import MAX_VEHICLES, write_compose

    if not 1 <= args.vehicles <= MAX_VEHICLES:
        print(f"heli-fleet compose: --vehicles {args.vehicles}: must be 1..{MAX_VEHICLES}", file=sys.stderr)
        return 2
    context = None if args.build_context == "none" else args.build_context
    try:
        written = write_compose(args.out, args.vehicles, args.realtime, context, args.secure, args.stack)
    except ValueError as exc:  # --stack with --secure
        print(f"heli-fleet compose: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {', '.join(str(p) for p in written)}")
    if args.stack:
        print(f"  on a swarm with the image on its nodes: docker stack deploy -c {args.out} heliform")
        return 0
    if args.secure:
        print(f"  the image runs as uid 10001: chown -R 10001:10001 {written[-1]} (its files are mode 0600)")
    print(f"  docker build -f docker/Dockerfile -t heliform . && docker compose -f {args.out} up")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``heli-fleet``."""
    args = _parser().parse_args(argv)
    out = getattr(args, "out", None) if args.command in ("sim", "up", "demo") else None
    if out is not None and (why := _writable(out)) is not None:
        print(f"heli-fleet {args.command}: --out {out}: cannot write there ({why})", file=sys.stderr)
        return 2
    try:
        return _run(args)
    except OSError as exc:
        if exc.errno != errno.ENOSPC:
            raise
        kept = sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) if out is not None else []
        print(f"heli-fleet {args.command}: disk full writing {exc.filename or out}; kept in {out}: "
              f"{', '.join(kept) or 'nothing'}", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    """The subcommand of ``args``."""
    try:
        if args.command == "sim":
            return _sim(args)
        if args.command == "up":
            return _up(args)
        if args.command == "compose":
            return _compose(args)
        if args.command == "demo":
            return _demo(args)
        if args.command == "keygen":
            return _keygen(args.file)
        if args.command == "secure":
            return _secure(args)
        if args.command == "warmup":
            from gcs_tools.fleet.warmup import warm_up_kernels

            warm_up_kernels(lambda line: print(line, flush=True))
            return 0
        if args.command == "campaign":
            return campaign_cli.run(args)
    except ConfigError as exc:
        print(f"heli-fleet: {exc}", file=sys.stderr)
        return 2
    except FileExistsError as exc:  # up --secure: a partial security folder
        print(f"heli-fleet: {exc}", file=sys.stderr)
        return 2
    except argparse.ArgumentTypeError as exc:  # --speed
        print(f"heli-fleet: --speed: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a fleet process that died before it was ready
        print(f"heli-fleet: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("heli-fleet: interrupted", file=sys.stderr)
        return 130
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())

"""Command line of ``heli-fleet``: run fleets (in-process now; SITL processes in later parts).

``heli-fleet sim --scenario NAME --out DIR [--controller fmnndo|no-observer|no-nn|pid]
[--duration S] [--seed N]`` flies a scenario with leader, followers and plant in one process
and writes ``DIR/report.json``, ``DIR/timeseries.npz`` and PNG plots.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fcs.control.gains import VARIANTS
from heliform.config import ConfigError
from heliform.scenario import available_scenarios, load_scenario

__all__ = ["main"]


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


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
    sim.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    for name in ("up", "demo", "compose"):
        sub.add_parser(name, help="(not built yet: issues 4 and 7)")
    return parser


def _sim(args: argparse.Namespace) -> int:
    from gcs_tools.inprocess import run_inprocess
    from gcs_tools.metrics import compute_metrics
    from gcs_tools.progress import ProgressBar
    from gcs_tools.report import build_report, write_timeseries
    from heliform.atomic import write_json_atomic

    scenario = load_scenario(args.scenario)
    duration = args.duration or scenario.duration_s
    progress = None if args.quiet else ProgressBar(f"{scenario.name}/{args.controller}", duration)
    rec = run_inprocess(scenario, args.controller, duration_s=duration, seed=args.seed, progress=progress)
    observers = args.controller != "pid"
    metrics = compute_metrics(rec, observers=observers)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    write_timeseries(out / "timeseries.npz", rec, observers)
    extra: dict = {"plots": []}
    if not args.no_plots:
        try:
            from gcs_tools.plots import plot_run

            figures = plot_run(out / "timeseries.npz", out, f"{scenario.name} / {args.controller}")
            extra["plots"] = [p.name for p in figures]
        except ImportError as exc:
            extra["plots_skipped"] = f"matplotlib not installed ({exc}); pip install 'heliform[plots]'"
    report = build_report(scenario.name, args.controller, "inprocess", rec, metrics, extra)
    write_json_atomic(out / "report.json", report)
    m = metrics
    def fmt(x: float | None, unit: str, missing: str = "never") -> str:
        return missing if x is None else f"{x:.3g} {unit}"
    print(f"{scenario.name} / {args.controller}: {report['vehicles']} followers, {report['duration_s']:.1f} s "
          f"simulated in {rec.wall_s:.2f} s ({report['real_time_factor']:.1f}x real time)")
    print(f"  max formation error after 15 s: {fmt(m['formation_error_max_after_15s_m'], 'm', 'n/a (shorter run)')}, "
          f"time to 0.1 m: {fmt(m['time_to_0p1m_s'], 's')}, to 0.02 m: {fmt(m['time_to_0p02m_s'], 's')}")
    print(f"  report: {out / 'report.json'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``heli-fleet``."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "sim":
            return _sim(args)
    except ConfigError as exc:
        print(f"heli-fleet: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("heli-fleet: interrupted", file=sys.stderr)
        return 130
    print(f"heli-fleet {args.command}: not built yet (issues 4 and 7); use `heli-fleet sim`", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

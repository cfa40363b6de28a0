"""``heli-fleet campaign FILE.toml --out DIR``: many in-process runs, resumable, with a summary.

The campaign file format and its expansion into runs: :mod:`gcs_tools.sim.campaign_file`;
execution, resume and the table: :mod:`gcs_tools.sim.campaign`; the summary and the page:
:mod:`gcs_tools.sim.campaign_report`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the ``campaign`` subcommand on ``heli-fleet``'s subparsers."""
    p = sub.add_parser("campaign", help="fly a campaign file (scenarios x controllers x seeds x sampled "
                                        "uncertainty x gain grid) in process, resumably; writes runs.csv, "
                                        "summary.json/csv and campaign.html")
    p.add_argument("file", help="campaign file (TOML) or a shipped campaign's name")
    p.add_argument("--out", required=True, type=Path, help="campaign directory (rerun to resume)")
    p.add_argument("--workers", type=_count, help="local worker processes (default: the CPU count)")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--scheduler", metavar="tcp://HOST:8786", help="run on this Dask scheduler's workers")
    engine.add_argument("--local-cluster", type=_count, metavar="N",
                        help="run on a Dask LocalCluster of N single-threaded worker processes")
    p.add_argument("--retry-failed", action="store_true", help="fly runs whose row is an error again")
    p.add_argument("--quiet", action="store_true", help="no progress line")


def run(args: argparse.Namespace) -> int:
    """Run the ``campaign`` subcommand; 0 when every run finished, 1 when some failed."""
    from gcs_tools.sim.campaign import run_campaign
    from gcs_tools.sim.campaign_file import load_campaign

    campaign = load_campaign(args.file)
    result = run_campaign(campaign, args.out, workers=args.workers, scheduler=args.scheduler,
                          local_cluster=args.local_cluster, quiet=args.quiet, retry_failed=args.retry_failed)
    print(f"campaign {campaign.name}: {result.total} runs ({result.flown} flown now, {result.skipped} from "
          f"{args.out / 'rows.jsonl'}), {result.failed} failed, {result.wall_s:.1f} s")
    print(f"  table: {args.out / 'runs.csv'}; summary: {args.out / 'summary.json'}; page: "
          f"{args.out / 'campaign.html'}")
    return 1 if result.failed else 0



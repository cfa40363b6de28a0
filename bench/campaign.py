"""Benchmark of ``heli-fleet campaign``: what a campaign adds to a run, and what workers buy.

Usage::

    python bench/campaign.py                 # JSON on stdout
    python bench/campaign.py --duration 10 --runs 8

``overhead``: in one process, a warm lone ``run_inprocess`` of the paper scenario (best of
``--repeats``) against a campaign run of the same scenario (:func:`gcs_tools.sim.campaign.run_one`:
scenario from its row, metrics, report.json), also best of ``--repeats``. ``ratio`` = campaign /
lone (target <= 1.1); ``ratio_with_metrics`` compares with run_inprocess + compute_metrics.

``scaling``: wall time of a small campaign (``--runs`` runs of ``--duration`` s, fmnndo) with 1 and
2 local worker processes, and with a 2-process Dask LocalCluster against 1 (target ratio <= 0.6).
Each campaign starts from an empty folder; the worker start-up (spawn, imports, the numba cache) is
included, as a user sees it.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from gcs_tools.sim.campaign import run_campaign, run_one
from gcs_tools.sim.campaign_file import parse_campaign
from heliform.config import Table


def _campaign(runs: int, duration: float):
    text = (f'[campaign]\nname = "bench"\nscenarios = ["paper"]\ncontrollers = ["fmnndo"]\n'
            f"seeds = {{first = 1, count = {runs}}}\nduration_s = {duration}\nbootstrap = 100\n")
    return parse_campaign(Table.from_text(text, source="bench"))


def overhead(duration: float, repeats: int) -> dict:
    from gcs_tools.sim.inprocess import run_inprocess
    from gcs_tools.sim.metrics import compute_metrics
    from heliform.scenario import load_scenario

    scenario = load_scenario("paper")
    row = _campaign(1, duration).runs[0].to_row()
    run_inprocess(scenario, "fmnndo", duration_s=duration, seed=1)  # warm: compile or load kernels
    lone, lone_metrics, campaign = [], [], []
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(repeats):
            t0 = time.perf_counter()
            rec = run_inprocess(scenario, "fmnndo", duration_s=duration, seed=1)
            t1 = time.perf_counter()
            compute_metrics(rec)
            t2 = time.perf_counter()
            result = run_one(row, folder)
            t3 = time.perf_counter()
            assert result["status"] == "ok", result["error"]
            lone.append(t1 - t0)
            lone_metrics.append(t2 - t0)
            campaign.append(t3 - t2)
    return {"duration_s": duration, "repeats": repeats, "lone_run_inprocess_s": min(lone),
            "lone_with_metrics_s": min(lone_metrics), "campaign_run_s": min(campaign),
            "ratio": min(campaign) / min(lone), "ratio_with_metrics": min(campaign) / min(lone_metrics),
            "target_ratio": 1.1}


def _wall(campaign, **engine) -> float:
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        result = run_campaign(campaign, Path(folder) / "out", quiet=True, **engine)
        assert result.failed == 0
        return time.perf_counter() - t0


def scaling(runs: int, duration: float, dask: bool) -> dict:
    campaign = _campaign(runs, duration)
    out: dict = {"runs": runs, "duration_s": duration, "target_ratio": 0.6}
    one, two = _wall(campaign, workers=1), _wall(campaign, workers=2)
    out["local"] = {"workers_1_s": one, "workers_2_s": two, "ratio": two / one}
    if dask:
        try:
            d1, d2 = _wall(campaign, local_cluster=1), _wall(campaign, local_cluster=2)
            out["local_cluster"] = {"workers_1_s": d1, "workers_2_s": d2, "ratio": d2 / d1}
        except RuntimeError as exc:
            out["local_cluster"] = {"skipped": str(exc)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s of each run (default 10)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--runs", type=int, default=8, help="runs of the scaling campaign (default 8)")
    parser.add_argument("--no-dask", action="store_true", help="skip the LocalCluster figures")
    parser.add_argument("--json", action="store_true", help="JSON on stdout (the only output; for bench/run.py)")
    args = parser.parse_args()
    result = {"overhead": overhead(args.duration, args.repeats),
              "scaling": scaling(args.runs, args.duration, not args.no_dask)}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

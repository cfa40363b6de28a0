"""Tune the outer observer's adaptive switching gain (docs/theory.md section 5.7) with Optuna.

The study searches ``adapt_rate``, ``adapt_leak``, ``adapt_band``, ``adapt_max`` and the filter's
``scale_max`` for ONE configuration that keeps both ends of issue 25's targets: the paper
scenario's chattering budget (theory 10.12: a < 0.01 rad per step, in every run) and the gusty
scenario's PID / FMNNDO RMS ratio after 15 s (median >= 2). Each trial flies campaign runs
(the plants, gust phases and seeds of ``heliform/campaigns/evidence.toml``): the paper seeds
whose chattering came closest to the budget, and a block of gusty seeds, against the PID runs of
the same gusty seeds (flown once; the PID does not use the observer).

Objective (maximised): the smaller of the two relative margins,
``1 - worst_a / 0.01`` and ``median_ratio / 2 - 1``; a paper run over 1e-3 m after 15 s or with
inputs out of limits scores -1. The study lives in an SQLite file in ``--out``, so a rerun resumes it.

Usage::

    python bench/tune_adaptive.py --out runs/tune --trials 30 [--workers 2] [--json]

The figures and the choice are in docs/theory.md section 17.1. Needs the ``tune`` extra (Optuna).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import statistics
import sys
from pathlib import Path

from gcs_tools.sim.campaign import run_one
from gcs_tools.sim.campaign_file import load_campaign

PAPER_SEEDS = (4, 36, 67, 68, 71, 81, 82, 87)  # the paper seeds nearest the budget with adapt_leak 10
GUSTY_SEEDS = tuple(range(1, 17))
BUDGET_A = 0.01  # rad per step (theory 10.12)
SPACE = {  # name: (low, high, log)
    "outer_observer.adapt_rate": (20.0, 300.0, True),
    "outer_observer.adapt_leak": (5.0, 40.0, True),
    "outer_observer.adapt_band": (0.005, 0.02, True),
    "outer_observer.adapt_max": (8.0, 24.0, False),
    "filter_scale_max": (3.0, 5.0, False),
}


def _rows(scenario: str, controller: str, seeds: tuple[int, ...], gains: dict) -> list[dict]:
    campaign = load_campaign("evidence")
    specs = [s for s in campaign.runs if s.scenario == scenario and s.controller == controller and s.seed in seeds]
    return [dataclasses.replace(s, gains={**s.gains, **gains}).to_row() for s in specs]


def _fly(pool, rows: list[dict], runs_dir: str) -> list[dict]:
    results = pool.starmap(run_one, [(row, runs_dir) for row in rows])
    failed = [r["error"] for r in results if r["status"] != "ok"]
    if failed:
        raise RuntimeError(f"{len(failed)} runs failed: {failed[0]}")
    return results


def score(paper: list[dict], gusty: list[dict], pid_rms: dict[int, float]) -> dict:
    """The trial's figures and its objective (see the module docstring)."""
    worst_a = max(r["metrics"]["chattering_a_rad"] for r in paper)
    paper_ok = all(r["metrics"]["formation_error_max_after_15s_m"] < 1e-3 and r["metrics"]["inputs_within_limits"]
                   for r in paper)
    ratios = [pid_rms[r["seed"]] / r["metrics"]["formation_error_rms_after_15s_m"] for r in gusty]
    ratio = statistics.median(ratios)
    objective = min(1.0 - worst_a / BUDGET_A, ratio / 2.0 - 1.0) if paper_ok else -1.0
    return {"objective": objective, "paper_worst_a_rad": worst_a, "gusty_median_ratio": ratio,
            "gusty_smallest_ratio": min(ratios), "paper_ok": paper_ok}


def main(argv: list[str] | None = None) -> int:
    import optuna

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="study folder (rerun to resume)")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print the best trial as JSON")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    runs_dir = str(args.out / "runs")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name="adaptive", direction="maximize", load_if_exists=True,
                                storage=f"sqlite:///{args.out / 'study.db'}",
                                sampler=optuna.samplers.TPESampler(seed=2026))
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        pid = _fly(pool, _rows("gusty", "pid", GUSTY_SEEDS, {}), runs_dir)
        pid_rms = {r["seed"]: r["metrics"]["formation_error_rms_after_15s_m"] for r in pid}

        def objective(trial: optuna.Trial) -> float:
            gains = {k: trial.suggest_float(k, lo, hi, log=log) for k, (lo, hi, log) in SPACE.items()}
            paper = _fly(pool, _rows("paper", "fmnndo", PAPER_SEEDS, gains), runs_dir)
            gusty = _fly(pool, _rows("gusty", "fmnndo", GUSTY_SEEDS, gains), runs_dir)
            figures = score(paper, gusty, pid_rms)
            for key, value in figures.items():
                trial.set_user_attr(key, value)
            print(f"trial {trial.number}: {json.dumps(gains)} -> {json.dumps(figures)}", flush=True)
            return figures["objective"]

        # the configuration of theory 5.7 first, so the study starts from the measured point
        if not study.trials:
            study.enqueue_trial({"outer_observer.adapt_rate": 60.0, "outer_observer.adapt_leak": 10.0,
                                 "outer_observer.adapt_band": 0.01, "outer_observer.adapt_max": 12.0,
                                 "filter_scale_max": 4.0})
        remaining = args.trials - len(study.trials)
        if remaining > 0:
            study.optimize(objective, n_trials=remaining)
    best = study.best_trial
    result = {"params": best.params, **best.user_attrs, "trials": len(study.trials)}
    print(json.dumps(result, indent=1) if args.json else f"best: {result}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

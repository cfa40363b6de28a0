"""The evidence table of docs/theory.md section 17.1 from a finished (or partial) ``evidence`` campaign.

Usage::

    python bench/evidence_table.py runs/evidence        # reads runs/evidence/rows.jsonl; Markdown on stdout

Per scenario and controller: runs, median RMS and max formation error after 15 s with their
percentile-bootstrap 95 % intervals (:func:`gcs_tools.sim.campaign_report.bootstrap_ci`, the campaign's
own intervals); the PID / FMNNDO RMS ratio, paired by seed (the same plant and disturbance: common random
numbers), its median and interval; the share of FMNNDO paper runs under 1e-3 m after 15 s with its
interval; the median and worst chattering per step (theory 10.12) and whether every run kept its inputs within limits.
Only seeds flown by every controller of a scenario count, so a partial campaign gives a paired table.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from gcs_tools.sim.campaign_report import bootstrap_ci

RESAMPLES, LEVEL = 2000, 0.95
CONTROLLERS = ("fmnndo", "no-nn", "no-observer", "pid")


def _ci(values: np.ndarray, stat=np.median) -> str:
    low, high = bootstrap_ci(values, stat, RESAMPLES, LEVEL, np.random.default_rng(0))
    return f"{stat(values):.3g} [{low:.3g}, {high:.3g}]"


def table(folder: Path) -> str:
    rows = [json.loads(line) for line in (folder / "rows.jsonl").read_text().splitlines() if line.strip()]
    ok = [r for r in rows if r["status"] == "ok"]
    by = {}
    for r in ok:
        by.setdefault(r["scenario"], {}).setdefault(r["controller"], {})[r["seed"]] = r["metrics"]
    out = ["| scenario | controller | runs | RMS after 15 s, m: median [95 % CI] | max after 15 s, m: median [95 % CI] "
           "| chattering a / b / T_T per step: median (worst) | inputs within limits |",
           "|---|---|---|---|---|---|---|"]
    notes = []
    for scenario in ("paper", "turbulence", "gusty"):
        if scenario not in by:
            continue
        flown = by[scenario]
        seeds = sorted(set.intersection(*(set(flown.get(c, {})) for c in CONTROLLERS)))
        if not seeds:
            continue
        for c in CONTROLLERS:
            m = [flown[c][s] for s in seeds]
            rms = np.array([x["formation_error_rms_after_15s_m"] for x in m])
            mx = np.array([x["formation_error_max_after_15s_m"] for x in m])
            ch = [(float(np.median([x[k] for x in m])), max(x[k] for x in m))
                  for k in ("chattering_a_rad", "chattering_b_rad", "chattering_T_T_N")]
            inside = sum(bool(x["inputs_within_limits"]) for x in m)
            out.append(f"| {scenario} | {c} | {len(m)} | {_ci(rms)} | {_ci(mx)} | "
                       + " / ".join(f"{med:.4f} ({worst:.4f})" for med, worst in ch) + f" | {inside} of {len(m)} |")
        ratio = np.array([flown["pid"][s]["formation_error_rms_after_15s_m"]
                          / flown["fmnndo"][s]["formation_error_rms_after_15s_m"] for s in seeds])
        notes.append(f"- {scenario}: PID / FMNNDO RMS after 15 s, paired by seed, {len(seeds)} seeds: median "
                     f"{_ci(ratio)}, smallest {ratio.min():.3g}")
        if scenario == "paper":
            under = np.array([flown["fmnndo"][s]["formation_error_max_after_15s_m"] < 1e-3 for s in seeds], float)
            notes.append(f"- paper: FMNNDO max after 15 s < 1e-3 m in {int(under.sum())} of {len(seeds)} runs "
                         f"(share {_ci(under, np.mean)})")
            budget = {"chattering_a_rad": 0.01, "chattering_b_rad": 0.005, "chattering_T_T_N": 0.05}  # theory 10.12
            over = sum(any(flown["fmnndo"][s][k] >= b for k, b in budget.items()) for s in seeds)
            notes.append(f"- paper: FMNNDO chattering at or over the budget of theory 10.12 (a 0.01 rad, b 0.005 rad, "
                         f"T_T 0.05 N per step) in {over} of {len(seeds)} runs")
    return "\n".join([*out, "", *notes])


if __name__ == "__main__":
    print(table(Path(sys.argv[1])))

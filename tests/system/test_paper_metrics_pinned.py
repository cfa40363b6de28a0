"""The paper scenario's metrics, in process and as a lockstep fleet, bit for bit as recorded.

``tests/data/paper_metrics.json`` holds the ``metrics`` of ``report.json`` from ``heli-fleet sim --scenario
paper`` and ``heli-fleet up --scenario paper --speed max`` as they were before the code was reorganised by
role (commit 97f5fa1). A change that moves any of them is a change of behaviour, not of structure: it has to
say so and record new figures here.
"""

from __future__ import annotations

import json

import pytest

from heliform import jit
from tests.support import ROOT

pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="recorded with the numba kernels")

PINNED = json.loads((ROOT / "tests" / "data" / "paper_metrics.json").read_text())


def test_the_in_process_paper_run_gives_the_recorded_metrics_bit_for_bit(run_cli, tmp_path):
    done = run_cli("gcs_tools.cli.fleet", "sim", "--scenario", "paper", "--no-plots", "--quiet",
                   "--out", str(tmp_path), timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert json.loads((tmp_path / "report.json").read_text())["metrics"] == PINNED["sim"]


def test_the_lockstep_paper_fleet_gives_the_recorded_metrics_bit_for_bit(paper_fleet_runs):
    """``heli-fleet up --scenario paper`` (lockstep, ``--speed max``, 30 s, one heli-fcs per vehicle):
    the first run of ``tests/system/conftest.py``'s ``paper_fleet_runs``. Its other process layouts
    fly its first 15 s bit for bit (tests/system/test_fleet_up.py)."""
    out = paper_fleet_runs[0]
    assert json.loads((out / "report.json").read_text())["metrics"] == PINNED["up"], out

"""heli-fleet campaign end to end: a tiny campaign of 2 s runs; rows, summary, page; resume after
SIGKILL with every run exactly once; a failing run is an error row; local and Dask give one table."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support import ROOT, reaped

pytestmark = pytest.mark.integration

CAMPAIGN = """[campaign]
name = "kill"
scenarios = ["paper"]
controllers = ["fmnndo"]
seeds = [1, 2, 3]
duration_s = 2.0
bootstrap = 200

[sample.uncertainty]
mass = [0.0, 0.2]

[gains]                      # 300 Hz: a period of 3333 us, not a multiple of the plant's: the run fails
"rates.outer_hz" = [200.0, 300.0]
"""


def _lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []


def _command(file: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "gcs_tools.cli.fleet", "campaign", str(file), "--out", str(out), *extra]


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaign")
    file, out = folder / "kill.toml", folder / "out"
    file.write_text(CAMPAIGN)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(_command(file, out, "--workers", "1"), env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    with reaped(proc):
        deadline = time.monotonic() + 240
        while len(_lines(out / "rows.jsonl")) < 1 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)  # the campaign process and its workers
        proc.wait()
    before = len(_lines(out / "rows.jsonl"))
    done = subprocess.run(_command(file, out, "--workers", "1"), env=env, capture_output=True, text=True,
                          timeout=300)
    return out, before, done


def test_resume_after_sigkill_flies_every_run_exactly_once(killed_and_resumed):
    out, before, done = killed_and_resumed
    assert 1 <= before < 6, "the kill came after the campaign ended"
    rows = _lines(out / "rows.jsonl")
    assert len(rows) == 6 and len({r["run_id"] for r in rows}) == 6
    assert done.returncode == 1  # some runs failed
    assert "campaign kill: 6/6 runs" in done.stderr


def test_a_failing_run_is_an_error_row(killed_and_resumed):
    out, _, _ = killed_and_resumed
    rows = {r["run_id"]: r for r in _lines(out / "rows.jsonl")}
    bad = [r for r in rows.values() if r["gains"]["rates.outer_hz"] == 300.0]
    assert len(bad) == 3 and all(r["status"] == "error" and "multiple of the plant period" in r["error"]
                                 for r in bad)
    good = [r for r in rows.values() if r["status"] == "ok"]
    assert len(good) == 3
    for r in good:
        report = json.loads((out / "runs" / r["run_id"] / "report.json").read_text())
        assert report["metrics"] == r["metrics"] and report["run"]["run_id"] == r["run_id"]


def test_table_summary_and_page(killed_and_resumed):
    out, _, _ = killed_and_resumed
    lines = (out / "runs.csv").read_text().splitlines()
    assert len(lines) == 7 and lines[0].startswith("run_id,scenario,controller,seed")
    ids = [line.split(",")[0] for line in lines[1:]]
    assert ids == sorted(ids)
    summary = json.loads((out / "summary.json").read_text())
    groups = summary["groups"]
    assert len(groups) == 2 and sum(g["runs"] for g in groups) == 6
    ok = next(g for g in groups if g["failed"] == 0)
    stats = ok["metrics"]["formation_error_final_m"]
    assert stats["n"] == 3 and stats["median_ci"][0] <= stats["median"] <= stats["median_ci"][1]
    assert stats["worst"] >= stats["p95"] >= stats["median"]
    page = (out / "campaign.html").read_text()
    assert "Failed runs" in page and "multiple of the plant period" in page
    assert "data:image/png;base64," in page or summary["campaign"]["plots_skipped"]
    assert (out / "summary.csv").read_text().count("\n") > 2


def test_local_cluster_gives_the_same_table(killed_and_resumed, tmp_path):
    pytest.importorskip("distributed")
    from gcs_tools.sim.campaign import run_campaign
    from gcs_tools.sim.campaign_file import load_campaign

    out, _, _ = killed_and_resumed
    campaign = load_campaign(out.parent / "kill.toml")
    result = run_campaign(campaign, tmp_path / "dask", local_cluster=2, quiet=True)
    assert result.flown == 6 and result.failed == 3
    assert (tmp_path / "dask" / "runs.csv").read_bytes() == (out / "runs.csv").read_bytes()

"""``heli-fleet sim`` as a user runs it: a real subprocess that writes a run directory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

REPORT_METRICS = {
    "formation_error_max_after_15s_m", "formation_error_rms_after_15s_m", "time_to_0p1m_s", "time_to_0p02m_s",
    "attitude_error_max_after_15s_rad", "outer_disturbance_estimation_error_rms",
    "inner_disturbance_estimation_error_rms", "chattering_a_rad", "chattering_b_rad", "chattering_T_T_N",
    "inputs_within_limits",
}


def test_sim_writes_report_time_series_and_plots(tmp_path: Path, run_cli) -> None:
    out = tmp_path / "run"
    result = run_cli("gcs_tools.cli.fleet", "sim", "--scenario", "paper", "--out", str(out), "--duration", "16")
    assert result.returncode == 0, result.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["scenario"] == "paper" and report["controller"] == "fmnndo" and report["mode"] == "inprocess"
    assert report["vehicles"] == 4 and report["duration_s"] == 16.0
    assert report["wall_s"] > 0 and report["real_time_factor"] > 0
    assert set(report["metrics"]) >= REPORT_METRICS
    assert report["metrics"]["time_to_0p1m_s"] < 6.0
    assert report["metrics"]["formation_error_max_after_15s_m"] < 1e-3
    for name in ("trajectories_3d", "formation_error", "attitude_tracking", "inputs", "disturbance_outer",
                 "disturbance_inner", "adaptive_parameters"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    series = np.load(out / "timeseries.npz")
    assert series["p_ned"].shape == (16 * 200, 4, 3)
    assert "100%" in result.stderr  # the progress bar ran
    assert "report:" in result.stdout


def test_sim_with_pid_reports_no_estimation_metrics(tmp_path: Path, run_cli) -> None:
    out = tmp_path / "pid"
    result = run_cli("gcs_tools.cli.fleet", "sim", "--scenario", "paper", "--controller", "pid", "--out", str(out),
                     "--duration", "2", "--no-plots", "--quiet")
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "report.json").read_text())["metrics"]
    assert metrics["outer_disturbance_estimation_error_rms"] is None
    assert metrics["formation_error_max_after_15s_m"] is None  # a 2 s run has no "after 15 s"


def test_sim_with_a_bad_scenario_file_names_the_field_and_exits_2(tmp_path: Path, run_cli) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\nname = "x"\nduration_s = "long"\n')
    result = run_cli("gcs_tools.cli.fleet", "sim", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert result.returncode == 2
    assert f"{bad}:3: scenario.duration_s" in result.stderr
    assert "Traceback" not in result.stderr


def test_sim_rejects_an_unknown_controller(tmp_path: Path, run_cli) -> None:
    result = run_cli("gcs_tools.cli.fleet", "sim", "--scenario", "paper", "--out", str(tmp_path), "--controller", "lqr")
    assert result.returncode == 2
    assert "invalid choice: 'lqr'" in result.stderr

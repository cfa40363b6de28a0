"""The run record of a fleet run (``heli-fleet up``): one directory with everything about it.

``DIR/config/fleet.toml``, ``DIR/config/scenario.toml``  copies of the configuration used
``DIR/tlogs/<who>.tlog``                 MAVLink telemetry per system (:mod:`gcs_tools.fleet.hub`)
``DIR/logs/<process>.log``               every process's output (:mod:`gcs_tools.fleet.launcher`)
``DIR/world_record.npz``, ``world_summary.json``  the world's record of true states and its summary
                                         (``world_record.stream`` instead if the world was killed)
``DIR/timeseries.npz``, ``DIR/*.png``    the time series and the figures (:mod:`gcs_tools.sim.report`, ``plots``)
``DIR/report.json``, ``DIR/report.html`` the report, and a self-contained page of it

The telemetry recorder is a :mod:`gcs_tools.fleet.hub` process (record only) on
``udp:127.0.0.1:(14530 + port offset)``, an extra ``[gcs] endpoints`` entry of the fleet files
the launcher writes. It runs in its own process, writes every datagram unbuffered, starts first
and stops last, so a killed flight controller or a Ctrl-C loses nothing it received.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from gcs_tools.fleet.launcher import FleetProcesses, ProcessRecord
from heliform.fleet import Fleet
from heliform.scenario import Scenario

__all__ = ["RECORDER_BASE_PORT", "copy_config", "copy_scenario", "finish_mission_record", "finish_record",
           "recorder_endpoint", "start_recorder", "telemetry_table"]

RECORDER_BASE_PORT = 14530


def recorder_endpoint(port_offset: int = 0) -> str:
    """The telemetry recorder's endpoint for a fleet on one machine."""
    return f"udp:127.0.0.1:{RECORDER_BASE_PORT + port_offset}"


def copy_config(fleet: Fleet, fleet_path: Path, out: Path) -> dict:
    """Copy the fleet file and its scenario into ``out/config``; return their paths (relative)."""
    folder = out / "config"
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(fleet_path, folder / "fleet.toml")
    return {"fleet": "config/fleet.toml", **copy_scenario(fleet.scenario, out)}


def copy_scenario(scenario: Scenario, out: Path) -> dict:
    """Copy the scenario file into ``out/config/scenario.toml`` (a shipped one from the package)."""
    source = scenario.root.source
    path = Path(source)
    if path.is_file():
        text = path.read_text(encoding="utf-8")
    else:  # a shipped scenario: "scenarios/<name>.toml" inside the package
        text = (resources.files("heliform") / source).read_text(encoding="utf-8")
    folder = out / "config"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.toml").write_text(text, encoding="utf-8")
    return {"scenario": "config/scenario.toml", "scenario_source": source}


def start_recorder(procs: FleetProcesses, fleet_path: Path, out: Path, endpoint: str | None) -> ProcessRecord | None:
    """Start the telemetry recorder on ``endpoint`` (None: no recorder) and wait until it listens."""
    if endpoint is None:
        return None
    record = procs.start("tlog", ["-m", "gcs_tools.fleet.hub", "--listen", endpoint, "--out", str(out / "tlogs"),
                                  "--fleet", str(fleet_path), "--no-relay"], stop_last=True)
    procs.wait_for_line(record, "ready: hub", 30.0)
    return record


def telemetry_table(out: Path, endpoint: str | None, skipped: str | None = None) -> dict:
    """The ``telemetry`` entry of the report: every ``.tlog`` with its frames and bytes."""
    from gcs_tools.sim.tlog import tlog_frames

    if endpoint is None:
        return {"skipped": skipped or "no telemetry recorder"}
    logs = {}
    for path in sorted((out / "tlogs").glob("*.tlog")):
        logs[path.stem] = {"file": f"tlogs/{path.name}", "frames": tlog_frames(path), "bytes": path.stat().st_size}
    return {"endpoint": endpoint, "logs": logs}


def finish_record(out: Path, fleet: Fleet, report: dict, record_path: Path | None, title: str,
                  plots: bool = True) -> dict:
    """Time series, metrics, figures (unless ``plots`` is False) and ``report.html`` from the
    world's record; returns the report with ``metrics``, ``plots`` (or why not) and
    ``world_record`` (how much the record kept: ``complete``, ``samples``, ``kept_s``; a killed
    world leaves all but its last simulated second, :mod:`sitl.world_record`) added. Every step
    that fails is named in the report instead of losing it."""
    from gcs_tools.sim.metrics import compute_metrics, safety_metrics
    from gcs_tools.sim.report import write_timeseries
    from gcs_tools.sim.world_record import load_world_record, record_exists, record_kept, recording_from_world

    report.setdefault("plots", [])
    if record_path is not None and record_exists(record_path):
        try:
            data = load_world_record(record_path)
            report["world_record"] = record_kept(data)
            rec = recording_from_world(fleet, data)
            if len(rec.t) > 1:
                report["metrics"] = compute_metrics(rec, observers=False)
                report["safety"] = safety_metrics(rec)
                write_timeseries(out / "timeseries.npz", rec, observers=False)
            else:
                report["metrics_skipped"] = "the world recorded fewer than two samples"
        except Exception as exc:  # a damaged record must not cost the report
            report["metrics_skipped"] = f"cannot read the world's record: {exc!r}"
    elif record_path is not None:
        report["metrics_skipped"] = "the world left no record"

    def draw() -> list[Path]:
        from gcs_tools.sim.plots import plot_run

        return plot_run(out / "timeseries.npz", out, title)

    return _figures_and_page(out, report, draw if plots else None)


def _figures_and_page(out: Path, report: dict, draw: Callable[[], list[Path]] | None) -> dict:
    """``report.json`` (first, before any figure), the figures (``draw()``, when ``timeseries.npz``
    exists; None: none asked for), ``report.json`` again and ``report.html``: a figure or page that
    cannot be made is named in the report instead of costing it."""
    from gcs_tools.sim.html_report import write_html
    from heliform.atomic import write_json_atomic

    write_json_atomic(out / "report.json", report)  # before the figures: a crash while drawing loses no metric
    if draw is None:
        report["plots_skipped"] = "not asked for (--no-plots)"
    elif (out / "timeseries.npz").exists():
        try:
            report["plots"] = [p.name for p in draw()]
        except ImportError as exc:
            report["plots_skipped"] = f"matplotlib not installed ({exc}); pip install 'heliform[plots]'"
        except Exception as exc:
            report["plots_skipped"] = f"plotting failed: {exc!r}"
    write_json_atomic(out / "report.json", report)
    try:
        write_html(report, out)
    except OSError as exc:
        report["html_error"] = f"cannot write report.html: {exc}"
        write_json_atomic(out / "report.json", report)
    return report


def finish_mission_record(out: Path, fleet: Fleet, report: dict, record_path: Path, telemetry: str | None,
                          title: str) -> dict:
    """The record of a mission run (:mod:`gcs_tools.missions.flight`): the telemetry table, formation
    errors by step from the tlogs, ``timeseries.npz`` (true states from the world's record), the
    figures and ``report.html``. Every step that fails is named in the report instead of losing it."""
    from gcs_tools.sim.mission_metrics import formation_series, leader_track, mission_metrics, write_mission_timeseries

    report["telemetry"] = telemetry_table(out, telemetry)
    report.setdefault("plots", [])
    try:
        series = formation_series(out / "tlogs", list(fleet.system_ids))
        report["metrics"] = mission_metrics(series, report["mission"]["steps"])
        steps_ok = sum(1 for step in report["mission"]["steps"] if step["ok"])
        report["metrics"]["mission_steps_ok"] = f"{steps_ok}/{report['mission']['steps_total']}"  # not only those tried
        track = leader_track(out / "tlogs", fleet.leader_system_id)
        write_mission_timeseries(out / "timeseries.npz", record_path, series, track)
        if not record_path.exists():
            report["metrics_skipped"] = "the world left no record of states (the figures show telemetry only)"
    except Exception as exc:  # a damaged log must not cost the report
        report["metrics_skipped"] = f"cannot read the telemetry or the world's record: {exc!r}"

    def draw() -> list[Path]:
        from gcs_tools.sim.plots import plot_mission

        return plot_mission(out / "timeseries.npz", report["mission"]["steps"], out, title)

    return _figures_and_page(out, report, draw)

"""Running a campaign: its runs on local worker processes or a Dask cluster, resumable.

``DIR/rows.jsonl``        one JSON row per finished run, appended (flushed and fsynced) as each
                          arrives; what resume reads: a run with a row is not flown again
``DIR/runs/<id>/report.json``  the report of each run (:mod:`gcs_tools.sim.report`), with its spec
``DIR/runs.csv``          the table: one row per run of the campaign, sorted by run id, every metric
                          flattened (:func:`gcs_tools.sim.campaign_report.flatten`)
``DIR/summary.json``, ``DIR/summary.csv``, ``DIR/campaign.html``, ``DIR/plots/``
                          :mod:`gcs_tools.sim.campaign_report`

A run that raises becomes a row with ``status = "error"`` and its error. Every run is a pure
function of its row (:class:`gcs_tools.sim.campaign_file.RunSpec`), so the table is the same
whichever engine flew it; wall times stay out of ``runs.csv`` for that reason.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from gcs_tools.sim.campaign_file import Campaign, RunSpec, apply_gains, scenario_for
from gcs_tools.sim.campaign_report import flatten, is_success, write_reports
from heliform.atomic import json_safe

__all__ = ["CampaignResult", "RowJournal", "run_batch", "run_campaign", "run_one"]

SPEC_COLUMNS = ("run_id", "scenario", "controller", "seed", "draw", "duration_s", "gains")


# -- one run, in a worker ----------------------------------------------------------------------
def run_one(row: dict, runs_dir: str) -> dict:
    """Fly the run of ``row`` (a :meth:`RunSpec.to_row`); write its report; return its result row.

    Never raises for a failing run: the result then has ``status = "error"`` and ``error``.
    """
    from gcs_tools.sim.inprocess import controller_config, run_inprocess
    from gcs_tools.sim.metrics import compute_metrics
    from gcs_tools.sim.report import build_report
    from heliform.atomic import write_json_atomic

    spec = RunSpec.from_row(row)
    result = {**spec.to_row(), "status": "ok", "error": None, "traceback": None, "metrics": {}, "wall_s": None}
    start = time.perf_counter()
    try:
        scenario = scenario_for(spec)
        config = apply_gains(controller_config(scenario, spec.controller), spec.gains)
        rec = run_inprocess(scenario, spec.controller, duration_s=spec.duration_s, seed=spec.seed, config=config)
        metrics = compute_metrics(rec, observers=spec.controller != "pid")
        report = build_report(scenario.name, spec.controller, "campaign", rec, metrics, {"run": spec.to_row()})
        folder = Path(runs_dir) / spec.run_id
        folder.mkdir(parents=True, exist_ok=True)
        write_json_atomic(folder / "report.json", report)
        result["metrics"] = metrics
    except Exception as exc:  # a failing run is a row, never a lost campaign
        result.update(status="error", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    result["wall_s"] = time.perf_counter() - start
    return result


def run_batch(rows: list[dict], runs_dir: str) -> list[dict]:
    """:func:`run_one` for each row in turn (one task: the worker keeps its compiled kernels)."""
    return [run_one(row, runs_dir) for row in rows]


def _watch_parent(parent_pid: int) -> None:
    """Worker initializer: leave when the campaign process is gone (killed: no one reaps us)."""
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


# -- the journal -------------------------------------------------------------------------------
class RowJournal:
    """The append-only ``rows.jsonl``: one row per line, each flushed and fsynced.

    A line cut short by a kill is dropped on open (the file is truncated after the last full line),
    so the next row starts on a line of its own.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: dict[str, dict] = {}  # the last row of each run id
        if path.exists():
            data = path.read_bytes()
            end = data.rfind(b"\n") + 1
            if end != len(data):
                os.truncate(path, end)
            for line in data[:end].splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue
                self.rows[row["run_id"]] = row
        self._file = path.open("a", encoding="utf-8")

    def append(self, row: dict) -> None:
        self._file.write(json.dumps(json_safe(row), sort_keys=True, allow_nan=False) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows[row["run_id"]] = row

    def close(self) -> None:
        self._file.close()


# -- engines -----------------------------------------------------------------------------------
def _batches(rows: list[dict], workers: int) -> list[list[dict]]:
    """Several runs per task when there are many (fewer round trips), at least 4 tasks per worker."""
    size = max(1, min(8, len(rows) // (4 * max(workers, 1))))
    return [rows[i:i + size] for i in range(0, len(rows), size)]


def _failed(batch: list[dict], why: str) -> list[dict]:
    return [{**row, "status": "error", "error": why, "traceback": None, "metrics": {}, "wall_s": None}
            for row in batch]


def _local(rows: list[dict], runs_dir: str, workers: int) -> Iterator[list[dict]]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_watch_parent,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(run_batch, batch, runs_dir): batch for batch in _batches(rows, workers)}
        for future in as_completed(futures):
            try:
                yield future.result()
            except Exception as exc:  # BrokenProcessPool: the worker died (killed, out of memory)
                yield _failed(futures[future], f"worker failed: {type(exc).__name__}: {exc}")


def _dask(rows: list[dict], runs_dir: str, scheduler: str | None, local_cluster: int | None) -> Iterator[list[dict]]:
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise RuntimeError(f"Dask is not installed ({exc}); pip install 'heliform[campaign]'") from None
    cluster = None
    if local_cluster is not None:
        cluster = LocalCluster(n_workers=local_cluster, threads_per_worker=1, processes=True,
                               dashboard_address=None, scheduler_port=0, silence_logs=40)
        client = Client(cluster)
        workers = local_cluster
    else:
        client = Client(scheduler)
        workers = max(1, len(client.scheduler_info().get("workers", {})))
    try:
        futures = {}
        for batch in _batches(rows, workers):
            futures[client.submit(run_batch, batch, runs_dir, pure=False)] = batch
        for future in dask_completed(list(futures)):
            try:
                yield future.result()
            except Exception as exc:  # KilledWorker, a lost connection
                yield _failed(futures[future], f"worker failed: {type(exc).__name__}: {exc}")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# -- progress ----------------------------------------------------------------------------------
class CampaignProgress:
    """``campaign NAME: 12/200 runs, 1 failed, 3.2 runs/min, ETA 58 min`` on a stream, flushed."""

    def __init__(self, name: str, total: int, done: int, failed: int, stream: TextIO | None = None) -> None:
        self.name, self.total, self.done, self.failed = name, total, done, failed
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start_done = done
        self.start = time.perf_counter()
        self._last = 0.0

    def line(self) -> str:
        elapsed = time.perf_counter() - self.start
        new = self.done - self.start_done
        eta = "?"
        if new > 0:
            left = (self.total - self.done) * elapsed / new
            eta = f"{left:.0f} s" if left < 120 else f"{left / 60:.1f} min"
        rate = f"{60 * new / elapsed:.1f} runs/min" if elapsed > 0 and new else "starting"
        return f"campaign {self.name}: {self.done}/{self.total} runs, {self.failed} failed, {rate}, ETA {eta}"

    def update(self, rows: list[dict], force: bool = False) -> None:
        self.done += len(rows)
        self.failed += sum(r["status"] != "ok" for r in rows)
        now = time.perf_counter()
        if not force and now - self._last < 1.0 and self.done < self.total:
            return
        self._last = now
        end = "\n" if not self.tty or self.done >= self.total else ""
        self.stream.write(("\r" if self.tty else "") + self.line() + end)
        self.stream.flush()


# -- the table ---------------------------------------------------------------------------------
def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, dict | list):
        return json.dumps(value, sort_keys=True)
    return str(value)


def table_rows(campaign: Campaign, rows: dict[str, dict]) -> list[dict]:
    """One flat dict per run of ``campaign`` that has a row, sorted by run id."""
    out = []
    for spec in sorted(campaign.runs, key=lambda s: s.run_id):
        row = rows.get(spec.run_id)
        if row is None:
            continue
        flat = {k: row[k] for k in SPEC_COLUMNS}
        flat["gains"] = spec.gains_label
        flat.update({f"sample.{k}": v for k, v in sorted(spec.sample.items())})
        flat.update({f"gain.{k}": v for k, v in sorted(spec.gains.items())})
        flat.update(status=row["status"], error=row["error"], success=is_success(row, campaign.success))
        # sorted: a row read back from rows.jsonl and one fresh from a worker order their keys differently
        flat.update(sorted(flatten(row.get("metrics") or {}).items()))
        out.append(flat)
    return out


def write_table(path: Path, rows: list[dict]) -> None:
    """``runs.csv``: every column any row has, in first-seen order; empty cells for null."""
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(list(columns))
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in columns])
    tmp.replace(path)


# -- the campaign ------------------------------------------------------------------------------
@dataclass
class CampaignResult:
    """What :func:`run_campaign` did: runs flown now, skipped (already in the journal), failed."""

    total: int
    flown: int
    skipped: int
    failed: int
    wall_s: float
    table: list[dict]


def _pending(campaign: Campaign, journal: RowJournal, retry_failed: bool) -> list[dict]:
    def done(spec: RunSpec) -> bool:
        row = journal.rows.get(spec.run_id)
        return row is not None and (row["status"] == "ok" or not retry_failed)

    return [spec.to_row() for spec in campaign.runs if not done(spec)]


def _engine(rows: list[dict], runs_dir: str, workers: int, scheduler: str | None,
            local_cluster: int | None) -> Iterable[list[dict]]:
    if not rows:
        return []
    if scheduler is not None or local_cluster is not None:
        return _dask(rows, runs_dir, scheduler, local_cluster)
    return _local(rows, runs_dir, workers)


def run_campaign(campaign: Campaign, out: Path, workers: int | None = None, scheduler: str | None = None,
                 local_cluster: int | None = None, quiet: bool = False, retry_failed: bool = False,
                 stream: TextIO | None = None,
                 on_rows: Callable[[list[dict]], None] | None = None) -> CampaignResult:
    """Fly every run of ``campaign`` that ``out/rows.jsonl`` lacks, then write the table and reports.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (default: the CPU count).
    scheduler : str, optional
        A Dask scheduler address (``tcp://HOST:8786``) instead of local workers.
    local_cluster : int, optional
        A Dask LocalCluster of this many single-threaded worker processes.
    retry_failed : bool
        Fly runs whose row is an error again (the newer row wins).
    """
    out.mkdir(parents=True, exist_ok=True)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    journal = RowJournal(out / "rows.jsonl")
    start = time.perf_counter()
    try:
        pending = _pending(campaign, journal, retry_failed)
        ids = {s.run_id for s in campaign.runs}
        before = [r for i, r in journal.rows.items() if i in ids and i not in {p["run_id"] for p in pending}]
        progress = CampaignProgress(campaign.name, len(campaign.runs), len(before),
                                    sum(r["status"] != "ok" for r in before), stream)
        if not quiet:
            progress.update([], force=True)
        workers = workers or os.cpu_count() or 1
        for rows in _engine(pending, str(runs_dir), workers, scheduler, local_cluster):
            for row in rows:
                journal.append(row)
            if on_rows is not None:
                on_rows(rows)
            if not quiet:
                progress.update(rows)
    finally:
        journal.close()
    table = table_rows(campaign, journal.rows)
    write_table(out / "runs.csv", table)
    failed = sum(r["status"] != "ok" for r in table)
    write_reports(campaign, table, out)
    return CampaignResult(len(campaign.runs), len(pending), len(campaign.runs) - len(pending), failed,
                          time.perf_counter() - start, table)

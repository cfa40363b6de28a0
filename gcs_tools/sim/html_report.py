"""``report.html``: one self-contained page per run, readable in any browser without its folder.

It shows what ended the run, the run's numbers, the metrics table, every process with its exit
status, the telemetry logs, and the figures, embedded as base64 PNG ``data:`` URIs (no file
next to it is needed). Everything comes from the ``report.json`` document; text is escaped.
"""

from __future__ import annotations

import base64
import html
import json
import math
import signal
from pathlib import Path

__all__ = ["describe_exit", "render_html", "write_html"]

_STYLE = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#f2f2f2}.bad{color:#b00020;font-weight:bold}.ok{color:#0a7d32;font-weight:bold}
figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}code{background:#f6f6f6;padding:0 3px}"""


def describe_exit(code: int | None, stopped_by_launcher: bool) -> str:
    """A process's end in words: "exit 0", "killed by SIGKILL", "running"."""
    if code is None:
        return "running"
    if code < 0:
        try:
            what = f"killed by {signal.Signals(-code).name}"
        except ValueError:
            what = f"killed by signal {-code}"
    else:
        what = f"exit {code}"
    return what + (" (stopped by the launcher)" if stopped_by_launcher else "")


def _value(value: object) -> str:
    if isinstance(value, float):
        return "n/a" if not math.isfinite(value) else f"{value:.4g}"
    if value is None:
        return "null"
    if isinstance(value, dict | list):
        return html.escape(json.dumps(value))
    return html.escape(str(value))


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell}</td>" for cell in row) + "</tr>\n" for row in rows)
    return f"<table>\n<tr>{head}</tr>\n{body}</table>\n"


def _mission(mission: dict) -> str:
    """The mission section: every step tried, with its outcome, link-clock times and answers."""
    e = html.escape
    rows = []
    for step in mission.get("steps", []):
        ok = "<span class=\"ok\">ok</span>" if step["ok"] else "<span class=\"bad\">failed</span>"
        rows.append([_value(step["index"] + 1), f"<code>{e(step['step'])}</code>", ok, _value(step["t_start_s"]),
                     _value(step["t_end_s"]), _value(step["wall_s"]), _value(step.get("formation_error_max_m")),
                     e(step.get("detail") or "; ".join(step.get("answers", [])))])
    tried, total = len(mission.get("steps", [])), mission.get("steps_total", 0)
    head = (f"<h2>Mission: {e(str(mission.get('name')))}</h2>\n<p>{e(str(mission.get('description', '')))}"
            f" ({tried} of {total} steps tried; times on the link clock, s)</p>\n")
    return head + _table(["#", "step", "outcome", "t start", "t end", "wall s", "largest formation error m",
                          "answers"], rows)


def render_html(report: dict, out_dir: Path) -> str:
    """The page of ``report`` (a ``report.json`` document); figures are read from ``out_dir``."""
    e = html.escape
    title = f"{report.get('scenario', '?')} / {report.get('mode', '?')}"
    ended = str(report.get("ended_by", "unknown"))
    clean = ended in ("duration", "stopped by signal", "mission complete") or ended.startswith("duration")
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>heliform run: {e(title)}"
             f"</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n<h1>heliform run: {e(title)}</h1>\n",
             f"<p>Ended by: <span class=\"{'ok' if clean else 'bad'}\" id=\"ended-by\">{e(ended)}</span></p>\n"]
    keys = ("vehicles", "controller", "duration_s", "wall_s", "real_time_factor", "seed", "kernel_backend")
    rows = [[e(k), _value(report[k])] for k in keys if k in report]
    parts.append("<h2>Run</h2>\n" + _table(["quantity", "value"], rows))
    mission = report.get("mission")
    if mission:
        parts.append(_mission(mission))
    metrics = report.get("metrics")
    if metrics:
        parts.append("<h2>Metrics</h2>\n<p>Definitions: <code>docs/report.md</code>.</p>\n"
                     + _table(["metric", "value"], [[e(k), _value(v)] for k, v in metrics.items()]))
    else:
        parts.append(f"<h2>Metrics</h2>\n<p>none: {e(str(report.get('metrics_skipped', 'no record of states')))}</p>\n")
    events = report.get("events") or []
    if events:
        parts.append("<h2>Events</h2>\n" + _table(["wall s", "what"], [[_value(ev.get("wall_s")), e(ev["what"])]
                                                                         for ev in events]))
    processes = report.get("processes") or []
    if processes:
        rows = [[e(p["name"]), e(str(p.get("pid"))), e(describe_exit(p.get("exit_code"),
                                                                     p.get("stopped_by_launcher", False))),
                 e(Path(p["log"]).name if p.get("log") else "")] for p in processes]
        parts.append("<h2>Processes</h2>\n" + _table(["process", "pid", "end", "log (logs/)"], rows))
    telemetry = report.get("telemetry") or {}
    if telemetry.get("logs"):
        rows = [[e(v["file"]), _value(v["frames"]), _value(v["bytes"])] for v in telemetry["logs"].values()]
        parts.append("<h2>Telemetry logs (tlogs/)</h2>\n" + _table(["file", "frames", "bytes"], rows))
    elif telemetry.get("skipped"):
        parts.append(f"<h2>Telemetry logs</h2>\n<p>{e(telemetry['skipped'])}</p>\n")
    figures = []
    for name in report.get("plots") or []:
        path = out_dir / name
        if not path.is_file():
            continue
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        figures.append(f"<figure><img alt=\"{e(path.stem)}\" src=\"data:image/png;base64,{data}\">"
                       f"<figcaption>{e(path.stem.replace('_', ' '))}</figcaption></figure>\n")
    if figures:
        parts.append("<h2>Figures</h2>\n" + "".join(figures))
    elif report.get("plots_skipped"):
        parts.append(f"<h2>Figures</h2>\n<p>{e(str(report['plots_skipped']))}</p>\n")
    parts.append("</body>\n</html>\n")
    return "".join(parts)


def write_html(report: dict, out_dir: Path) -> Path:
    """Write ``out_dir/report.html`` (atomically: a temporary file renamed); return its path."""
    path = out_dir / "report.html"
    tmp = path.with_suffix(".html.tmp")
    tmp.write_text(render_html(report, out_dir), encoding="utf-8")
    tmp.replace(path)
    return path

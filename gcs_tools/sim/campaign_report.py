"""A campaign's summary: per (scenario, controller, gain point) statistics, box plots, one HTML page.

``DIR/summary.json``  per group: runs, failed, success rate, and per metric n, missing (null: e.g.
                      never settled), median, p95, worst (the largest: every metric is an error or a
                      time), mean, and percentile-bootstrap confidence intervals of the median, the
                      p95 and the success rate (``numpy.random.default_rng(0)``, ``campaign.bootstrap``
                      resamples, level ``campaign.confidence``)
``DIR/summary.csv``   the same, one line per (group, metric)
``DIR/plots/box_*.png``  box plots of the main metrics, one box per group (matplotlib, optional)
``DIR/campaign.html`` self-contained: the tables and the figures embedded as ``data:`` URIs
"""

from __future__ import annotations

import base64
import csv
import html
import math
import re
from pathlib import Path

import numpy as np

from heliform.atomic import write_json_atomic

__all__ = ["bootstrap_ci", "flatten", "is_success", "summarize", "write_reports"]

BOX_METRICS = ("formation_error_max_after_15s_m", "formation_error_rms_after_15s_m", "formation_error_final_m",
               "time_to_0p1m_s", "attitude_error_max_after_15s_rad", "chattering_a_rad")
HTML_METRICS = ("formation_error_max_after_15s_m", "formation_error_final_m", "time_to_0p1m_s",
                "attitude_error_max_after_15s_rad")
GROUP_KEYS = ("scenario", "controller", "gains")
BOOTSTRAP_SEED = 0

_STYLE = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#f2f2f2}.bad{color:#b00020;font-weight:bold}.ok{color:#0a7d32;font-weight:bold}
figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}code{background:#f6f6f6;padding:0 3px}"""


def flatten(metrics: dict, prefix: str = "") -> dict:
    """``{"input_ranges": {"T_M_N": [lo, hi]}}`` -> ``{"input_ranges.T_M_N.0": lo, ...}``."""
    out: dict = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif isinstance(value, list | tuple):
            out.update(flatten({str(i): v for i, v in enumerate(value)}, name + "."))
        else:
            out[name] = value
    return out


def is_success(row: dict, criteria: dict) -> bool:
    """A finished run whose boolean metrics match and numeric metrics are <= their bound (null fails)."""
    if row.get("status") != "ok":
        return False
    metrics = flatten(row.get("metrics") or {})
    for key, want in criteria.items():
        value = metrics.get(key)
        if isinstance(want, bool):
            if value is not want:
                return False
        elif value is None or isinstance(value, bool) or not value <= want:
            return False
    return True


def bootstrap_ci(values: np.ndarray, stat, resamples: int, confidence: float,
                 rng: np.random.Generator) -> tuple[float, float]:
    """Percentile bootstrap interval of ``stat(sample, axis=1)`` over ``values (n,)``."""
    index = rng.integers(0, values.size, size=(resamples, values.size))
    stats = stat(values[index], axis=1)
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return float(low), float(high)


def _p95(x: np.ndarray, axis: int | None = None) -> np.ndarray:
    return np.percentile(x, 95.0, axis=axis)


def _metric_stats(values: list, resamples: int, confidence: float) -> dict:
    present = np.array([v for v in values if v is not None], dtype=float)
    stats: dict = {"n": int(present.size), "missing": len(values) - int(present.size)}
    if present.size == 0:
        return stats | {"median": None, "p95": None, "worst": None, "mean": None,
                        "median_ci": None, "p95_ci": None}
    stats.update(median=float(np.median(present)), p95=float(_p95(present)), worst=float(present.max()),
                 mean=float(present.mean()))
    stats["median_ci"] = list(bootstrap_ci(present, np.median, resamples, confidence,
                                           np.random.default_rng(BOOTSTRAP_SEED)))
    stats["p95_ci"] = list(bootstrap_ci(present, _p95, resamples, confidence, np.random.default_rng(BOOTSTRAP_SEED)))
    return stats


def _numeric_columns(table: list[dict]) -> list[str]:
    """Metric columns (after ``success``) holding numbers, not booleans, in table order."""
    columns: dict[str, None] = {}
    for row in table:
        keys = list(row)
        for key in keys[keys.index("success") + 1:]:
            value = row[key]
            if isinstance(value, int | float) and not isinstance(value, bool):
                columns[key] = None
    return list(columns)


def summarize(table: list[dict], resamples: int = 2000, confidence: float = 0.95) -> list[dict]:
    """One entry per (scenario, controller, gains) of ``table`` (rows of ``runs.csv``), sorted."""
    groups: dict[tuple, list[dict]] = {}
    for row in table:
        groups.setdefault(tuple(row[k] for k in GROUP_KEYS), []).append(row)
    columns = _numeric_columns(table)
    out = []
    for key in sorted(groups):
        rows = groups[key]
        ok = [r for r in rows if r["status"] == "ok"]
        success = np.array([float(r["success"]) for r in rows])
        entry = dict(zip(GROUP_KEYS, key, strict=True))
        entry.update(runs=len(rows), failed=len(rows) - len(ok), success_rate=float(success.mean()),
                     success_ci=list(bootstrap_ci(success, np.mean, resamples, confidence,
                                                  np.random.default_rng(BOOTSTRAP_SEED))))
        entry["metrics"] = {c: _metric_stats([r.get(c) for r in ok], resamples, confidence) for c in columns}
        out.append(entry)
    return out


def _write_summary_csv(path: Path, summary: list[dict]) -> None:
    header = [*GROUP_KEYS, "runs", "failed", "success_rate", "success_ci_low", "success_ci_high", "metric", "n",
              "missing", "median", "median_ci_low", "median_ci_high", "p95", "p95_ci_low", "p95_ci_high", "worst",
              "mean"]

    def cell(x: object) -> str:
        return "" if x is None else repr(x) if isinstance(x, float) else str(x)

    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for g in summary:
            head = [g[k] for k in GROUP_KEYS] + [g["runs"], g["failed"], g["success_rate"], *g["success_ci"]]
            for metric, s in g["metrics"].items():
                mci, pci = s["median_ci"] or [None, None], s["p95_ci"] or [None, None]
                writer.writerow([cell(x) for x in (*head, metric, s["n"], s["missing"], s["median"], *mci,
                                                   s["p95"], *pci, s["worst"], s["mean"])])
    tmp.replace(path)


def group_label(g: dict, common: frozenset[str] = frozenset()) -> str:
    """``paper/fmnndo`` or ``paper/fmnndo [outer_nftsm.k2=0.8]``, leaving out the ``common`` gain items."""
    label = f"{g['scenario']}/{g['controller']}"
    items = [item for item in gain_items(g["gains"]) if item not in common]
    return f"{label} [{', '.join(items)}]" if items else label


def gain_items(gains: str) -> list[str]:
    """``"a=1, b=[2.0, 3.0]"`` -> ``["a=1", "b=[2.0, 3.0]"]`` (a list value keeps its commas)."""
    return re.split(r", (?=[\w.]+=)", gains) if gains else []


def common_gains(summary: list[dict]) -> frozenset[str]:
    """The gain items every group of ``summary`` shares: a plot's labels name only the ones that differ
    (the evidence campaign pins 13 fields, the same in every group)."""
    sets = [set(gain_items(g["gains"])) for g in summary]
    return frozenset(set.intersection(*sets)) if len(sets) > 1 else frozenset()


def box_plots(table: list[dict], summary: list[dict], folder: Path) -> list[Path]:
    """One PNG per metric of :data:`BOX_METRICS` with data: a box per group (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    common = common_gains(summary)
    for metric in BOX_METRICS:
        data, labels = [], []
        for g in summary:
            values = [r.get(metric) for r in table if r["status"] == "ok" and all(r[k] == g[k] for k in GROUP_KEYS)]
            values = [v for v in values if v is not None]
            if values:
                data.append(values)
                labels.append(group_label(g, common))
        if not data:
            continue
        fig, ax = plt.subplots(figsize=(max(5.0, 1.4 * len(data) + 2.0), 4.0))
        ax.boxplot(data, whis=(5, 95))
        ax.set_xticks(range(1, len(data) + 1), labels, rotation=20, ha="right")
        ax.set_title(metric.replace("_", " "))
        ax.grid(True, axis="y", alpha=0.3)
        fig.tight_layout()
        path = folder / f"box_{metric}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def _fmt(x: object) -> str:
    if x is None:
        return "null"
    if isinstance(x, float):
        return "n/a" if not math.isfinite(x) else f"{x:.4g}"
    return html.escape(str(x))


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>\n" for row in rows)
    return f"<table>\n<tr>{head}</tr>\n{body}</table>\n"


def _ci(pair: list | None) -> str:
    return "" if not pair else f" [{_fmt(pair[0])}, {_fmt(pair[1])}]"


def render_campaign_html(info: dict, summary: list[dict], table: list[dict], figures: list[Path],
                         plots_skipped: str | None) -> str:
    """The campaign page: runs, success, main metrics per group, failures, figures."""
    e = html.escape
    title = f"heliform campaign: {e(info['name'])}"
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{title}</title>\n"
             f"<style>{_STYLE}</style>\n</head>\n<body>\n<h1>{title}</h1>\n<p>{e(info.get('description', ''))}</p>\n"]
    parts.append(_table(["quantity", "value"], [[e(k), _fmt(info[k])] for k in
                                                 ("source", "runs", "failed", "success", "confidence", "bootstrap")]))
    level = f"{100 * info['confidence']:.0f} %"
    rows = []
    for g in summary:
        cells = [e(group_label(g)), _fmt(g["runs"]),
                 f"<span class=\"{'bad' if g['failed'] else 'ok'}\">{g['failed']}</span>",
                 f"{_fmt(g['success_rate'])}{_ci(g['success_ci'])}"]
        for metric in HTML_METRICS:
            s = g["metrics"].get(metric)
            cells.append("" if s is None or s["median"] is None else
                         f"{_fmt(s['median'])}{_ci(s['median_ci'])} / {_fmt(s['p95'])} / {_fmt(s['worst'])}")
        rows.append(cells)
    parts.append(f"<h2>Summary</h2>\n<p>Metrics: median [{level} bootstrap interval] / p95 / worst, over the runs "
                 "that finished; definitions in <code>docs/report.md</code>. The full table: "
                 "<code>summary.csv</code>, every run: <code>runs.csv</code>.</p>\n"
                 + _table(["group", "runs", "failed", "success rate", *HTML_METRICS], rows))
    failures = [r for r in table if r["status"] != "ok"]
    if failures:
        parts.append("<h2>Failed runs</h2>\n" + _table(
            ["run id", "scenario", "controller", "seed", "gains", "error"],
            [[f"<code>{e(r['run_id'])}</code>", e(r["scenario"]), e(r["controller"]), _fmt(r["seed"]),
              e(r["gains"]), f"<span class=\"bad\">{e(str(r['error']))}</span>"] for r in failures[:100]]))
    if figures:
        parts.append("<h2>Figures</h2>\n" + "".join(
            f"<figure><img alt=\"{e(p.stem)}\" src=\"data:image/png;base64,"
            f"{base64.b64encode(p.read_bytes()).decode('ascii')}\"><figcaption>{e(p.stem.replace('_', ' '))}"
            "</figcaption></figure>\n" for p in figures))
    elif plots_skipped:
        parts.append(f"<h2>Figures</h2>\n<p>{e(plots_skipped)}</p>\n")
    parts.append("</body>\n</html>\n")
    return "".join(parts)


def write_reports(campaign, table: list[dict], out: Path) -> dict:
    """Write ``summary.json``, ``summary.csv``, the box plots and ``campaign.html``; return summary.json."""
    summary = summarize(table, campaign.bootstrap, campaign.confidence)
    figures: list[Path] = []
    skipped = None
    try:
        figures = box_plots(table, summary, out / "plots")
    except ImportError as exc:
        skipped = f"no box plots: matplotlib not installed ({exc}); pip install 'heliform[plots]'"
    info = {"name": campaign.name, "description": campaign.description, "source": campaign.source,
            "runs": len(table), "total": len(campaign.runs), "failed": sum(r["status"] != "ok" for r in table),
            "success": campaign.success, "confidence": campaign.confidence, "bootstrap": campaign.bootstrap,
            "bootstrap_seed": BOOTSTRAP_SEED, "plots": [p.name for p in figures], "plots_skipped": skipped}
    document = {"campaign": info, "groups": summary}
    write_json_atomic(out / "summary.json", document)
    _write_summary_csv(out / "summary.csv", summary)
    page = out / "campaign.html"
    tmp = page.with_suffix(".html.tmp")
    tmp.write_text(render_campaign_html(info, summary, table, figures, skipped), encoding="utf-8")
    tmp.replace(page)
    return document

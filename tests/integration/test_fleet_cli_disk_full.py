"""``heli-fleet sim`` on a full disk: a real 64 KiB tmpfs, too small for the time series (about 300 KB).

The report (report.json, written atomically and first) is kept; the error is one line naming what
was kept; no traceback. Needs root to mount (skipped otherwise).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from gcs_tools.cli.fleet import main


@pytest.fixture
def small_disk(tmp_path: Path):
    mount = tmp_path / "small"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {made.stderr.decode(errors='replace').strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


def test_a_full_disk_keeps_report_json_and_says_so_in_one_line(capsys, small_disk: Path) -> None:
    out = small_disk / "run"
    code = main(["sim", "--scenario", "paper", "--out", str(out), "--duration", "1", "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("heli-fleet sim: disk full writing ") and err.count("\n") == 1
    assert err.rstrip().endswith(f"kept in {out}: config, report.json")
    report = json.loads((out / "report.json").read_text())
    assert report["scenario"] == "paper" and report["metrics"]["formation_error_final_m"] > 0.0
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left

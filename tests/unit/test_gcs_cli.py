"""``heli-gcs`` commands that need no fleet: plots of a recorded run, usage errors."""

from __future__ import annotations

from pathlib import Path


def test_plot_writes_the_figures_of_a_recorded_run(tmp_path: Path, run_cli) -> None:
    out = tmp_path / "run"
    made = run_cli("gcs_tools.cli.fleet", "sim", "--scenario", "paper", "--out", str(out), "--duration", "1",
                   "--no-plots", "--quiet")
    assert made.returncode == 0, made.stderr
    assert not list(out.glob("*.png"))
    result = run_cli("gcs_tools.cli.gcs", "plot", str(out), "--out", str(tmp_path / "figures"))
    assert result.returncode == 0, result.stderr
    for name in ("formation_error", "trajectories_3d", "inputs"):
        assert (tmp_path / "figures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_of_a_directory_without_a_recording_says_so_and_exits_2(tmp_path: Path, run_cli) -> None:
    result = run_cli("gcs_tools.cli.gcs", "plot", str(tmp_path))
    assert result.returncode == 2 and "no timeseries.npz" in result.stderr


def test_a_malformed_listen_address_is_a_usage_error(run_cli) -> None:
    result = run_cli("gcs_tools.cli.gcs", "--listen", "nowhere", "status", "--once")
    assert result.returncode == 2 and "expected udp:HOST:PORT" in result.stderr

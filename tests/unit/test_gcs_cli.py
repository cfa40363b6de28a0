"""``heli-gcs`` commands that need no fleet: plots of a recorded run, usage errors."""

from __future__ import annotations

from pathlib import Path

import pytest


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


def run_main(capsys, *argv: str) -> tuple[int, str]:
    """``heli-gcs`` in process: its exit status (argparse's SystemExit too) and its stderr."""
    from gcs_tools.cli.gcs import main

    try:
        code = main(list(argv))
    except SystemExit as stop:
        code = stop.code
    return code, capsys.readouterr().err


@pytest.fixture
def fleet5(tmp_path: Path) -> Path:
    from gcs_tools.fleet.launcher import write_fleet_file
    from gcs_tools.fleet.up import idle_scenario

    return write_fleet_file(tmp_path / "fleet.toml", str(idle_scenario(tmp_path / "idle5.toml", 5)))


@pytest.mark.parametrize(("argv", "message"), [
    (["--port-offset", "1000x", "status"], "argument --port-offset: expected a number, got '1000x'"),
    (["--port-offset", "-1", "status"], "argument --port-offset: -1: must be 0..50895"),
    (["--port-offset", "50896", "status"], "argument --port-offset: 50896: must be 0..50895"),
    (["--wait", "0", "arm", "--all"], "argument --wait: 0: must be 0.1..3600"),
    (["arm", "--ids", "1,x"], "argument --ids: expected system ids like 1,3, got '1,x'"),
    (["arm", "--ids", "0,3"], "argument --ids: system id 0 outside 1..254"),
    (["arm", "--id", "1,2"], "argument --id: one system id, got '1,2' (--ids I,J names several)"),
    (["arm", "--all", "--ids", "1"], "argument --ids: not allowed with argument --all"),
    (["--fleet", "f.toml", "--run", "d", "status"], "argument --run: not allowed with argument --fleet"),
    (["--listen", "127.0.0.1:1", "--port-offset", "1", "status"], "--listen and --port-offset both name the port"),
    (["status", "--rate", "0"], "argument --rate: 0: must be 0.1..100"),
    (["--run", "nowhere", "status"], "--run nowhere: no config/fleet.toml (a run directory of heli-fleet up)"),
])
def test_a_bad_argument_is_one_line_on_stderr_and_exit_2(capsys, argv: list[str], message: str) -> None:
    code, err = run_main(capsys, *argv)
    assert code == 2
    assert message in err.splitlines()[-1] and "Traceback" not in err


def test_ids_the_fleet_file_does_not_have_are_refused_before_anything_listens(capsys, fleet5: Path) -> None:
    code, err = run_main(capsys, "--fleet", str(fleet5), "arm", "--ids", "2,6,7")
    assert code == 2
    assert err == f"heli-gcs: follower(s) 6, 7 not in the fleet ({fleet5}: 1..5)\n"


def test_a_missing_fleet_file_is_a_usage_error_naming_it(capsys, tmp_path: Path) -> None:
    code, err = run_main(capsys, "--fleet", str(tmp_path / "none.toml"), "arm", "--all")
    assert code == 2 and len(err.splitlines()) == 1 and "none.toml" in err


def test_the_listen_address_comes_from_the_fleet_file_then_the_port_offset(fleet5: Path) -> None:
    from gcs_tools.cli.gcs import _listen_address, _parser
    from heliform.fleet import load_fleet

    def address(*argv: str, fleet=None):
        return _listen_address(_parser().parse_args([*argv, "status"]), fleet)

    fleet = load_fleet(fleet5)
    assert address() == ("127.0.0.1", 14550)
    assert address("--port-offset", "1000") == ("127.0.0.1", 15550)
    assert address("--fleet", str(fleet5), fleet=fleet) == fleet.gcs_addresses[0]
    assert address("--fleet", str(fleet5), "--listen", "127.0.0.1:9999", fleet=fleet) == ("127.0.0.1", 9999)

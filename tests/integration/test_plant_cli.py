"""heli-sitl on the command line: trim as JSON and as a table, configuration errors, serve."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sitl.cli import main


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sitl.cli", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_trim_json_run_as_a_process_prints_the_theory_trim():
    result = run("trim", "--json")
    assert result.returncode == 0, result.stderr
    values = json.loads(result.stdout)
    assert set(values) == {"T_M_N", "T_T_N", "a_rad", "b_rad", "phi_rad", "theta_rad", "residual"}
    # theory 2.6, to half a unit of the last quoted digit
    expected = {
        "T_M_N": (48.027, 5e-4),
        "T_T_N": (2.430, 5e-4),
        "a_rad": (0.01716, 5e-6),
        "b_rad": (0.00804, 5e-6),
        "phi_rad": (0.04253, 5e-6),
        "theta_rad": (-0.01715, 5e-6),
    }
    for key, (value, tolerance) in expected.items():
        assert abs(values[key] - value) < tolerance, key
    assert values["residual"] < 1e-9


def test_trim_without_json_prints_a_table_with_degrees(capsys):
    assert main(["trim", "--airframe", "xcell60"]) == 0
    out = capsys.readouterr().out
    assert "hover trim of xcell60" in out
    assert "48.027" in out
    assert "2.437 deg" in out  # phi


def test_a_bad_airframe_file_prints_file_line_field_and_exits_2(tmp_path):
    path = tmp_path / "heavy.toml"
    path.write_text("[mass]\nmass_kg = -1.0\nJx_kgm2 = 0.1\nJy_kgm2 = 0.2\nJz_kgm2 = 0.2\n[rotor]\n")
    result = run("trim", "--airframe", str(path))
    assert result.returncode == 2
    assert f"{path}:2: mass.mass_kg: = -1.0: must be > 0.0" in result.stderr
    assert "Traceback" not in result.stderr


def test_an_unknown_airframe_name_exits_2_and_lists_the_shipped_ones(capsys):
    assert main(["trim", "--airframe", "bell47"]) == 2
    assert "unknown airframe (shipped: xcell60" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["serve"], []])
def test_serve_without_a_fleet_file_and_a_missing_command_exit_2(argv, capsys):
    assert main(argv) == 2
    if argv:
        assert "the following arguments are required: --config" in capsys.readouterr().err

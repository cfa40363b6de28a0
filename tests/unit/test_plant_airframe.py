"""Airframe files as the plant loads them: a bad field is named with its line."""

from __future__ import annotations

from importlib import resources

import pytest

from heliform.airframe import load_airframe
from heliform.config import ConfigError

SHIPPED = (resources.files("heliform") / "airframes" / "xcell60.toml").read_text(encoding="utf-8")


def line_of(text: str, start: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if line.startswith(start))


def edited(old: str, new: str) -> str:
    assert old in SHIPPED
    return SHIPPED.replace(old, new, 1)


def test_a_copy_of_the_shipped_file_loads_from_a_path(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(SHIPPED)
    assert load_airframe(path) == load_airframe("xcell60")


@pytest.mark.parametrize(
    ("old", "new", "field", "line_start", "problem"),
    [
        ("mass_kg = 4.9\n", "", "mass.mass_kg", "[mass]", "missing required field"),
        ("mass_kg = 4.9", "mass_kg = -4.9", "mass.mass_kg", "mass_kg", "must be > 0.0"),
        ("T_M_max_N = 120.0", "T_M_max_N = 40.0", "limits.T_M_max_N", "T_M_max_N", "cannot lift 4.9 kg"),
        ("h_M_m = 0.2943", 'h_M_m = "high"', "rotor.h_M_m", "h_M_m", "must be a number"),
        ("Jx_kgm2 = 0.142413", "Jx_kgm2 = 0.9", "mass.Jx_kgm2", "Jx_kgm2", "triangle inequality"),
        ("flap_tau_s = 0.0", "flap_tau_s = -0.07", "actuators.flap_tau_s", "flap_tau_s", "must be >= 0.0"),
        ("CQ_M = 0.004452", "CQ_M = 0.004452\nCQ_X = 1.0", "rotor.CQ_X", "CQ_X", "unknown field"),
    ],
)
def test_a_bad_airframe_file_names_the_field_and_its_line(tmp_path, old, new, field, line_start, problem):
    text = edited(old, new)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_airframe(path)
    line = line_of(text, line_start)
    assert err.value.field == field
    assert err.value.line == line
    assert problem in err.value.message
    assert str(err.value).startswith(f"{path}:{line}: {field}: ")

"""The parameter protocol's store: every gain and rate, validated, persisted atomically."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fcs.control.gains import controller_tree
from fcs.params import PARAMS, ParamError, ParamStore
from heliform.config import ConfigError


def store(tmp_path: Path) -> ParamStore:
    return ParamStore(controller_tree(), tmp_path / "vehicle_1.json")


def test_every_parameter_id_fits_mavlink_and_reads_its_reference_value(tmp_path: Path) -> None:
    s = store(tmp_path)
    assert len(PARAMS) == len(set(s.names())) >= 40
    assert all(len(name) <= 16 for name in s.names())
    assert s.value("OO_K2") == 1.0
    assert s.value("IN_G2") == pytest.approx(1.15)
    assert s.value("RATE_OUTER_HZ") == 200.0
    assert s.value("FLT_L_PITCH") == 50.0
    assert s.value("TKO_ALT_M") == 10.0


def test_a_change_reaches_the_controller_config_and_survives_a_restart(tmp_path: Path) -> None:
    s = store(tmp_path)
    assert s.set("OO_K2", 6.0, armed=False) == 6.0
    assert s.config.outer_observer.k2 == 6.0
    again = store(tmp_path)
    assert again.value("OO_K2") == 6.0 and again.config.outer_observer.k2 == 6.0
    assert json.loads((tmp_path / "vehicle_1.json").read_text()) == {"OO_K2": 6.0}


@pytest.mark.parametrize(
    ("name", "value", "armed", "reason"),
    [
        ("OO_K2", -1.0, False, "outside"),
        ("IN_G2", 2.5, False, "outside"),
        ("ON_G1", 1.2, False, "gamma1"),          # in range, but gamma1 must exceed gamma2 = 1.5
        ("RATE_OUTER_HZ", 250.0, False, "fleet-wide"),
        ("OO_K2", float("nan"), False, "finite"),
        ("OO_K2", 3.0, True, "disarmed"),
        ("CTRL_VARIANT", 1.5, False, "integer"),
        ("NO_SUCH_PARAM", 1.0, False, "unknown"),
    ],
)
def test_an_invalid_change_is_refused_with_a_reason_and_changes_nothing(
    tmp_path: Path, name: str, value: float, armed: bool, reason: str
) -> None:
    s = store(tmp_path)
    before = {n: s.value(n) for n in s.names()}
    with pytest.raises(ParamError, match=reason):
        s.set(name, value, armed=armed)
    assert {n: s.value(n) for n in s.names()} == before
    assert not (tmp_path / "vehicle_1.json").exists()


def test_service_parameters_change_in_flight(tmp_path: Path) -> None:
    s = store(tmp_path)
    assert s.set("TKO_SPEED", 2.0, armed=True) == 2.0
    assert s.service("takeoff_speed_mps") == 2.0


def test_a_broken_parameter_file_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "vehicle_1.json").write_text('{"OO_K2": "fast"}')
    with pytest.raises(ConfigError, match="map names to numbers"):
        store(tmp_path)
    (tmp_path / "vehicle_1.json").write_text('{"XX": 1}')
    with pytest.raises(ConfigError, match="unknown parameter"):
        store(tmp_path)

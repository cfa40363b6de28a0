"""Scenarios and controller parameters are data: validated on load, errors name field and line."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_tools.sim.inprocess import build_graph
from heliform.config import ConfigError, Table, key_lines
from heliform.controller_config import load_controller_config
from heliform.scenario import available_scenarios, load_scenario

PAPER = (Path(__file__).resolve().parents[2] / "heliform" / "scenarios" / "paper.toml").read_text()


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


def line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if needle in line)


@pytest.mark.parametrize("name", ["paper", "turbulence", "gusty", "drag", "reshape", "figure8"])
def test_every_shipped_scenario_loads_with_four_followers_and_a_valid_graph(name: str) -> None:
    scenario = load_scenario(name)
    assert scenario.n == 4
    assert build_graph(scenario).sigma_min() > 0
    load_controller_config(scenario.table("controller") if "controller" in scenario.root else None)
    assert name in available_scenarios()


@pytest.mark.parametrize(
    ("old", "new", "field", "needle"),
    [
        ("duration_s = 30.0", "duration_s = -1.0", "scenario.duration_s", "duration_s"),
        ("mass = 0.10", "mass = -1.5", "uncertainty.mass", "mass = -1.5"),
        ("radius_m = 8.0", "radius_m = 8.0\nspeed = 3", "leader.speed", "speed = 3"),
        ("slots_ned_m = [[2.0, 2.0, 0.0], ", "slots_ned_m = [", "formation.slots_ned_m", "slots_ned_m"),
        ('airframe = "xcell60"', 'airframe = "nope"', "scenario.airframe", "airframe ="),
    ],
)
def test_bad_scenario_field_is_named_with_its_line(tmp_path: Path, old: str, new: str, field: str, needle: str) -> None:
    text = PAPER.replace(old, new)
    assert text != PAPER
    with pytest.raises(ConfigError) as info:
        scenario = load_scenario(write(tmp_path, text))
        from fcs.control.trajectory import trajectory_from_spec
        from heliform.trajectory_spec import parse_trajectory

        trajectory_from_spec(parse_trajectory(scenario.table("leader")))
    assert info.value.field == field
    assert info.value.line == line_of(text, needle)
    assert str(info.value).startswith(f"{tmp_path / 'scenario.toml'}:{info.value.line}: {field}")


def test_unreachable_follower_in_a_scenario_graph_is_a_config_error_at_the_graph_table(tmp_path: Path) -> None:
    text = PAPER.replace("leader = [1, 0, 0, 1]", "leader = [1, 0, 0, 0]").replace(
        "             [0, 0, 1, 0]]", "             [0, 0, 0, 0]]"
    )
    scenario = load_scenario(write(tmp_path, text))
    with pytest.raises(ConfigError, match=r"follower\(s\) 4 cannot be reached") as info:
        build_graph(scenario)
    assert info.value.line == line_of(text, "[graph]")


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("[inner.nftsm]\ngamma2 = 2.5\n", "inner.nftsm.gamma2"),
        ("[outer.observer]\nk2 = 0.0\n", "outer.observer.k2"),
        ("[rates]\nouter_hz = 300.0\n", "rates.outer_hz"),
        ("[filter]\nL = [50.0, 50.0]\n", "filter.L"),
        ("[outer.observer]\nk9 = 1.0\n", "outer.observer.k9"),
    ],
)
def test_bad_controller_override_names_field_and_line(override: str, field: str) -> None:
    table = Table.from_text(override, source="override.toml")
    with pytest.raises(ConfigError) as info:
        load_controller_config(table)
    assert info.value.field == field
    assert info.value.line == 2
    assert info.value.source == "override.toml"


def test_controller_override_changes_only_the_fields_it_names() -> None:
    config = load_controller_config(Table.from_text("[outer.observer]\nGamma = 20.0\n"))
    assert config.outer_observer.Gamma == 20.0
    assert config.outer_observer.k2 == load_controller_config().outer_observer.k2


def test_no_nn_variant_switches_both_networks_off() -> None:
    config = load_controller_config(variant="no-nn")
    assert config.outer_observer.Gamma == 0.0 and config.inner_observer.Gamma == 0.0
    assert config.use_observer


def test_invalid_toml_syntax_reports_its_line() -> None:
    with pytest.raises(ConfigError) as info:
        Table.from_text("[a]\nx = 1\ny = = 2\n", source="bad.toml")
    assert info.value.line == 3


def test_key_lines_maps_tables_arrays_of_tables_and_keys() -> None:
    lines = key_lines('a = 1\n[t]\nb = 2\n[[d]]\nc = 3\n[[d]]\nc = 4\n[t.u]\n"q" = 5\n')
    assert lines == {"a": 1, "t": 2, "t.b": 3, "d[0]": 4, "d[0].c": 5, "d[1]": 6, "d[1].c": 7, "t.u": 8, "t.u.q": 9}

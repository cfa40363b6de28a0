"""The ``[sensors]`` table of a scenario file (heliform/scenario.py) and the shipped sensor scenarios."""

from __future__ import annotations

import pytest

from heliform.config import ConfigError, Table
from heliform.scenario import load_scenario, parse_scenario
from tests.support import ROOT

PAPER = (ROOT / "heliform" / "scenarios" / "paper.toml").read_text()


def with_sensors(table: str) -> str:
    return PAPER + "\n" + table + "\n"


@pytest.mark.parametrize(("name", "profile"), [("paper", "truth"), ("paper-rtk", "rtk"), ("paper-gps", "standard")])
def test_shipped_scenarios_name_their_sensor_profile(name: str, profile: str) -> None:
    assert load_scenario(name).sensor_profile == profile


def test_the_sensor_scenarios_are_the_paper_scenario_on_other_sensors() -> None:
    strip = {"scenario", "sensors"}
    paper = load_scenario("paper").root.data
    for name in ("paper-rtk", "paper-gps"):
        other = load_scenario(name).root.data
        assert {k: v for k, v in other.items() if k not in strip} == {k: v for k, v in paper.items() if k not in strip}
        assert {k: v for k, v in other["scenario"].items() if k not in ("name", "description")} == \
            {k: v for k, v in paper["scenario"].items() if k not in ("name", "description")}


@pytest.mark.parametrize(("table", "message"), [
    ('[sensors]\nprofile = "lidar"', "sensors.profile"),
    ("[sensors]\nprofile = 3", "must be a string"),
    ('[sensors]\nprofile = "rtk"\nrate_hz = 10', "rate_hz"),
])
def test_a_bad_sensors_table_names_the_field_and_its_line(table: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_scenario(Table.from_text(with_sensors(table), source="s.toml"))
    assert message in str(err.value)
    assert "s.toml:" in str(err.value)


def test_an_empty_sensors_table_is_the_truth() -> None:
    assert parse_scenario(Table.from_text(with_sensors("[sensors]"), source="s.toml")).sensor_profile == "truth"

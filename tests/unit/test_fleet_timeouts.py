"""The fleet file's two lockstep waits (heliform.fleet): a follower's wait for its neighbours
must end before the world's wait for the follower's answer, else a dead neighbour gets the
waiting vehicle blamed (Part 14)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from heliform.config import ConfigError, Table
from heliform.fleet import parse_fleet


def _fleet(fleet_lines: str = "", world_lines: str = ""):
    text = f'[fleet]\nname = "t"\nscenario = "paper"\n{fleet_lines}\n[world]\nbase_port = 4560\n{world_lines}\n'
    return parse_fleet(Table.from_text(text, source="fleet.toml"), Path("/nonexistent"))


@pytest.mark.parametrize(("fleet_lines", "world_lines", "wait_s", "step_s"), [
    ("", "", 1.0, 2.0),                                      # the defaults
    ("", "step_timeout_s = 1.0", 0.5, 1.0),                  # a short step timeout halves the default wait
    ("", "step_timeout_s = 5.0", 1.0, 5.0),
    ("neighbour_timeout_s = 0.3", "step_timeout_s = 0.5", 0.3, 0.5),
    ("neighbour_timeout_s = 1.9", "", 1.9, 2.0),
])
def test_a_neighbour_wait_shorter_than_the_step_timeout_is_taken(
        fleet_lines: str, world_lines: str, wait_s: float, step_s: float) -> None:
    fleet = _fleet(fleet_lines, world_lines)
    assert (fleet.neighbour_timeout_s, fleet.step_timeout_s) == (wait_s, step_s)
    assert fleet.neighbour_timeout_s < fleet.step_timeout_s


@pytest.mark.parametrize(("fleet_lines", "world_lines", "step_at"), [
    ("neighbour_timeout_s = 2.0", "step_timeout_s = 2.0", "fleet.toml:7"),  # as long: refused too
    ("neighbour_timeout_s = 3", "step_timeout_s = 1.5", "fleet.toml:7"),
    ("neighbour_timeout_s = 2.5", "", "default"),
])
def test_a_neighbour_wait_as_long_as_the_step_timeout_or_longer_is_refused_naming_both_fields_and_lines(
        fleet_lines: str, world_lines: str, step_at: str) -> None:
    with pytest.raises(ConfigError) as caught:
        _fleet(fleet_lines, world_lines)
    err = caught.value
    assert (err.source, err.line, err.field) == ("fleet.toml", 4, "fleet.neighbour_timeout_s")
    text = str(err)
    assert text.startswith("fleet.toml:4: fleet.neighbour_timeout_s: = ")
    assert "must be shorter than world.step_timeout_s = " in text and f"({step_at})" in text


def test_a_neighbour_wait_that_is_no_positive_number_is_refused() -> None:
    with pytest.raises(ConfigError, match=re.escape("fleet.toml:4: fleet.neighbour_timeout_s: = 0.0: must be > 0.0")):
        _fleet("neighbour_timeout_s = 0")

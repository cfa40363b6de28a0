"""A shipped name (``paper``) loads the shipped file even when the working directory holds a folder of that name.

Seen: ``heli-fleet campaign`` run from a directory where an earlier campaign had written its output
folder ``paper`` failed with "campaign.scenarios: 'paper': cannot read: Is a directory". Only a file
is a file argument; anything else is a shipped name.
"""

from __future__ import annotations

import pytest

from gcs_tools.sim.campaign_file import load_campaign
from heliform.airframe import load_airframe
from heliform.scenario import load_scenario

pytestmark = pytest.mark.unit


@pytest.mark.parametrize(("load", "name", "attribute", "expected"), [
    (load_scenario, "paper", "name", "paper"),
    (load_airframe, "xcell60", "name", "xcell60"),
    (load_campaign, "paper-seeds", "name", "paper-seeds"),
])
def test_a_folder_named_like_a_shipped_file_does_not_shadow_it(tmp_path, monkeypatch, load, name, attribute,
                                                                 expected):
    (tmp_path / name).mkdir()
    monkeypatch.chdir(tmp_path)
    assert getattr(load(name), attribute) == expected


def test_a_campaign_file_next_to_a_folder_named_like_its_scenario_loads(tmp_path, monkeypatch):
    (tmp_path / "paper").mkdir()
    (tmp_path / "c.toml").write_text('[campaign]\nname = "c"\nscenarios = ["paper"]\ncontrollers = ["pid"]\n'
                                     'seeds = [1]\n', encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    campaign = load_campaign("c.toml")
    assert [spec.scenario for spec in campaign.runs] == ["paper"]

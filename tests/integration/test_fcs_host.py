"""Several followers in one heli-fcs process (fcs.host): the ``--id`` forms, and what is refused.

That a fleet with two vehicles per process flies the same time series, bit for bit, as one
process per vehicle is checked in tests/system/test_fleet_up.py (the two runs of the paper scenario).
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from fcs.host import NodeHost, parse_ids
from gcs_tools.fleet.launcher import write_fleet_file
from gcs_tools.fleet.up import AUTO_SPIN_WAIT_US, auto_spin_wait_us, process_groups
from heliform.fleet import load_fleet
from tests.support import ROOT


@pytest.mark.parametrize(("text", "ids"), [
    ("3", [3]),
    ("1,2,4", [1, 2, 4]),
    ("1-4", [1, 2, 3, 4]),
    ("6,1-3", [1, 2, 3, 6]),
    (" 2 , 5 ", [2, 5]),
])
def test_the_id_option_names_one_vehicle_a_list_or_a_range(text: str, ids: list[int]) -> None:
    assert parse_ids(text) == ids


@pytest.mark.parametrize(("text", "says"), [
    ("", "expected"),
    ("a", "expected"),
    ("1-", "expected"),
    ("-3", "expected"),
    ("1;2", "expected"),
    ("3-1", "empty range"),
    ("1,2,1", "twice"),
    ("1-3,2", "twice"),
])
def test_a_malformed_id_option_is_refused_with_what_is_wrong(text: str, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        parse_ids(text)


def test_a_host_needs_a_node() -> None:
    with pytest.raises(ValueError, match="at least one node"):
        NodeHost([])


@pytest.mark.parametrize(("n", "per_process", "groups"), [
    (4, 1, [[1], [2], [3], [4]]),
    (4, 2, [[1, 2], [3, 4]]),
    (5, 2, [[1, 2], [3, 4], [5]]),
    (4, 8, [[1, 2, 3, 4]]),
])
def test_the_launcher_groups_consecutive_followers_per_process(tmp_path, n, per_process, groups) -> None:
    from gcs_tools.fleet.up import idle_scenario

    scenario = idle_scenario(tmp_path / "idle.toml", n)
    fleet = load_fleet(write_fleet_file(tmp_path / "fleet.toml", str(scenario), vehicles_per_process=per_process))
    assert fleet.vehicles_per_process == per_process
    assert process_groups(fleet) == groups


def test_vehicles_per_process_below_one_is_refused_naming_the_field_and_line(tmp_path) -> None:
    from heliform.config import ConfigError

    path = write_fleet_file(tmp_path / "fleet.toml", "paper", vehicles_per_process=0)
    with pytest.raises(ConfigError) as caught:
        load_fleet(path)
    text = str(caught.value)
    line = next(i for i, row in enumerate(path.read_text().splitlines(), 1) if row.startswith("vehicles_per_process"))
    assert "vehicles_per_process" in text and f":{line}" in text


def test_several_vehicles_per_process_in_real_time_are_refused_naming_the_field_and_line(tmp_path) -> None:
    from heliform.config import ConfigError

    path = write_fleet_file(tmp_path / "fleet.toml", "paper", clock="realtime", vehicles_per_process=2)
    with pytest.raises(ConfigError) as caught:
        load_fleet(path)
    line = next(i for i, row in enumerate(path.read_text().splitlines(), 1) if row.startswith("vehicles_per_process"))
    assert "lockstep" in str(caught.value) and f":{line}: fleet.vehicles_per_process" in str(caught.value)


@pytest.mark.parametrize(("clock", "speed", "per_process", "cores", "spin_us"), [
    ("lockstep", 0.0, 4, 2, AUTO_SPIN_WAIT_US),  # world + one heli-fcs on 2 cores: each has one
    ("lockstep", 0.0, 2, 2, 0),  # world + 2 heli-fcs on 2 cores
    ("lockstep", 0.0, 2, 4, AUTO_SPIN_WAIT_US),
    ("lockstep", 0.0, 1, 2, 0),  # world + leader + 4 heli-fcs
    ("lockstep", 0.0, 1, 8, AUTO_SPIN_WAIT_US),
    ("lockstep", 1.0, 4, 2, 0),  # paced: the turns are far apart, nothing to gain
    ("realtime", 0.0, 1, 8, 0),
])
def test_the_launcher_busy_polls_only_when_each_busy_process_has_a_core(tmp_path, clock, speed, per_process, cores,
                                                                        spin_us) -> None:
    if clock == "realtime":
        per_process = 1  # (several per process need the lockstep clock)
    fleet = load_fleet(write_fleet_file(tmp_path / "fleet.toml", "paper", clock=clock, speed=speed,
                                        vehicles_per_process=per_process))
    assert auto_spin_wait_us(fleet, cores=cores) == spin_us


def test_a_lone_follower_with_room_for_more_per_process_still_counts_the_leaders_own_process(tmp_path) -> None:
    from gcs_tools.fleet.up import idle_scenario, leader_apart

    scenario = idle_scenario(tmp_path / "idle1.toml", 1)
    fleet = load_fleet(write_fleet_file(tmp_path / "fleet.toml", str(scenario), vehicles_per_process=4))
    assert leader_apart(process_groups(fleet))  # world, leader, fcs1: three busy processes
    assert auto_spin_wait_us(fleet, cores=2) == 0 and auto_spin_wait_us(fleet, cores=3) == AUTO_SPIN_WAIT_US


def test_busy_polling_in_real_time_is_refused_naming_the_field_and_line(tmp_path) -> None:
    from heliform.config import ConfigError

    path = write_fleet_file(tmp_path / "fleet.toml", "paper", clock="realtime", spin_wait_us=500)
    with pytest.raises(ConfigError) as caught:
        load_fleet(path)
    line = next(i for i, row in enumerate(path.read_text().splitlines(), 1) if row.startswith("spin_wait_us"))
    assert f":{line}: fleet.spin_wait_us" in str(caught.value) and "lockstep" in str(caught.value)


def test_a_lockstep_fleet_file_keeps_its_busy_polling_and_shares_plant_connections_by_default(tmp_path) -> None:
    fleet = load_fleet(write_fleet_file(tmp_path / "fleet.toml", "paper", spin_wait_us=1500))
    assert (fleet.spin_wait_us, fleet.share_plant_connection) == (1500, True)
    assert load_fleet(write_fleet_file(tmp_path / "plain.toml", "paper")).spin_wait_us == 0


def test_heli_fcs_refuses_several_vehicles_on_a_real_time_fleet(tmp_path) -> None:
    fleet = write_fleet_file(tmp_path / "fleet.toml", "paper", clock="realtime", zenoh_port=1)
    run = subprocess.run([sys.executable, "-m", "fcs.cli", "--config", str(fleet), "--id", "1-2"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert run.returncode == 2 and "need the lockstep clock" in run.stderr, run.stderr


@pytest.mark.parametrize(("args", "says"), [
    (["--id", "1,1"], "given twice"),
    (["--id", "1-9"], "followers 1..4"),
    (["--id", "1,2", "--plant", "tcp:127.0.0.1:4560"], "one endpoint"),
])
def test_heli_fcs_refuses_a_bad_vehicle_list_before_it_starts(tmp_path, args: list[str], says: str) -> None:
    fleet = write_fleet_file(tmp_path / "fleet.toml", "paper", zenoh_port=1)  # nothing may get as far as Zenoh
    run = subprocess.run([sys.executable, "-m", "fcs.cli", "--config", str(fleet), *args],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert run.returncode == 2, run.stdout + run.stderr
    assert says in run.stderr

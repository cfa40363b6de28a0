"""The HIL link budget, serial endpoints and loop timing: refusals with numbers, statistics."""

from __future__ import annotations

import numpy as np
import pytest

from fcs.loop_timing import LoopTiming
from fcs.plant_link import plant_link_from_endpoint
from heliform.airframe import load_airframe
from heliform.link.endpoints import parse_serial_endpoint
from heliform.link_budget import (
    LinkBudgetError,
    check_budget,
    exchanges_per_second,
    fleet_link_budget,
    hil_link_budget,
)
from heliform.scenario import load_scenario
from heliform.schedule import LoopSchedule

SCHEDULE = LoopSchedule.from_scenario(load_scenario("paper"))


def test_the_reference_rates_exchange_600_states_per_second():
    assert exchanges_per_second(SCHEDULE) == pytest.approx(600.0)
    assert exchanges_per_second(LoopSchedule(2000, 4000, 2000)) == pytest.approx(500.0)


def test_the_budget_counts_every_message_of_each_direction():
    budget = hil_link_budget(SCHEDULE, 250.0, 10.0, 50.0)
    assert budget.down["ODOMETRY"] == (600.0, 245)
    assert budget.up["HIL_ACTUATOR_CONTROLS"] == (600.0, 93)
    assert budget.down_bytes_per_s == pytest.approx(600 * 245 + 250 * 77 + 10 * 51 + 50 * 76)
    assert budget.up_bytes_per_s == pytest.approx(600 * 93 + 21)


@pytest.mark.parametrize(("baud", "fits"), [(921_600, False), (1_500_000, False), (2_000_000, True),
                                            (3_000_000, True)])
def test_a_line_too_slow_for_the_reference_rates_is_refused_with_the_numbers(baud, fits):
    budget = hil_link_budget(SCHEDULE, 250.0, 10.0, 50.0)
    endpoint = parse_serial_endpoint(f"serial:/dev/ttyUSB0:{baud}")
    if fits:
        assert check_budget(budget, endpoint) <= 0.9
    else:
        with pytest.raises(LinkBudgetError) as info:
            check_budget(budget, endpoint)
        text = str(info.value)
        assert "170,560 B/s" in text and f"{baud / 10:,.0f} B/s" in text and "1,895,112 baud" in text


def test_a_fleet_on_sensors_budgets_hil_sensor_at_the_imu_rate_and_hil_gps_at_the_gnss_rate(tmp_path):
    from gcs_tools.fleet.launcher import write_fleet_file
    from heliform.fleet import load_fleet

    truth = fleet_link_budget(load_fleet(write_fleet_file(tmp_path / "a" / "fleet.toml", "paper")))
    rtk = fleet_link_budget(load_fleet(write_fleet_file(tmp_path / "b" / "fleet.toml", "paper-rtk")))
    gps = fleet_link_budget(load_fleet(write_fleet_file(tmp_path / "c" / "fleet.toml", "paper-gps")))
    assert (truth.down["HIL_SENSOR"][0], truth.down["HIL_GPS"][0]) == (250.0, 10.0)  # [world] hil_*_hz
    assert (rtk.down["HIL_SENSOR"][0], rtk.down["HIL_GPS"][0]) == (500.0, 10.0)  # 500 Hz inner loop, 10 Hz RTK
    assert (gps.down["HIL_SENSOR"][0], gps.down["HIL_GPS"][0]) == (500.0, 5.0)
    assert rtk.down_bytes_per_s - truth.down_bytes_per_s == pytest.approx(250 * 77)


def test_lower_rates_fit_a_921600_baud_line():
    slow = LoopSchedule(4000, 10_000, 4000)  # 250 / 100 Hz: 250 + 100 - 50 = 300 states/s
    assert check_budget(hil_link_budget(slow, 50.0, 5.0, 10.0), parse_serial_endpoint("serial:/dev/x:921600")) < 0.9


@pytest.mark.parametrize(("text", "says"), [("serial:/dev/ttyUSB0", "serial:DEVICE:BAUD"),
                                            ("serial:/dev/ttyUSB0:fast", "not an integer"),
                                            ("serial:/dev/ttyUSB0:300", "outside"),
                                            ("tty:/dev/ttyUSB0:921600", "serial:DEVICE:BAUD")])
def test_a_bad_serial_endpoint_is_refused_saying_what_is_wrong(text, says):
    with pytest.raises(ValueError, match=says):
        parse_serial_endpoint(text)


@pytest.mark.parametrize("text", ["tcp:localhost", "udp::4560", "tcp:host:99999", "ftp:host:21"])
def test_a_bad_plant_endpoint_is_refused(text):
    with pytest.raises(ValueError, match="expected tcp:HOST:PORT"):
        plant_link_from_endpoint(text, 1, load_airframe())


def test_heli_fcs_refuses_an_over_budget_serial_line_before_starting(run_cli, tmp_path):
    from gcs_tools.fleet.launcher import write_fleet_file

    fleet = write_fleet_file(tmp_path / "fleet.toml", "paper", clock="realtime")
    result = run_cli("fcs.cli", "--config", str(fleet), "--id", "1", "--plant", "serial:/dev/ttyUSB9:921600")
    assert result.returncode == 2
    assert "does not fit" in result.stderr and "92,160 B/s" in result.stderr and "185 % full" in result.stderr


def test_heli_sitl_refuses_an_over_budget_vehicle_link_before_opening_anything(run_cli, tmp_path):
    from gcs_tools.fleet.launcher import write_fleet_file

    fleet = write_fleet_file(tmp_path / "fleet.toml", "paper", clock="realtime")
    result = run_cli("sitl.cli", "serve", "--config", str(fleet), "--vehicle-link", "2=serial:/dev/ttyUSB9:115200")
    assert result.returncode == 2 and "does not fit" in result.stderr and "11,520 B/s" in result.stderr
    result = run_cli("sitl.cli", "serve", "--config", str(fleet), "--vehicle-link", "7=serial:/dev/ttyUSB9:3000000")
    assert result.returncode == 2 and "system ids [7]" in result.stderr


def test_loop_timing_reports_period_jitter_percentiles_and_overruns():
    timing = LoopTiming("inner", 0.002, 0.002, window=100)
    assert timing.summary()["jitter_p99_us"] is None
    starts = np.cumsum([0.002] * 98 + [0.0035, 0.0005])  # one late tick, then a short one
    for k, started in enumerate(starts):
        timing.tick(float(started), 0.0025 if k == 50 else 0.0001)
    s = timing.summary()
    assert s["runs"] == 100 and s["overruns"] == 1
    assert s["jitter_p50_us"] == pytest.approx(0.0, abs=1e-6)
    assert s["period_max_us"] == pytest.approx(3500.0) and s["max_compute_us"] == pytest.approx(2500.0)
    assert s["jitter_p99_us"] > 1000.0

"""heli-fcs flying on its sensors (Part 17): real processes on loopback, lockstep, ``paper-rtk``.

The world sends each follower its seeded sensor models as ``HIL_SENSOR`` (every IMU sample) and
``HIL_GPS`` (each fix delivered), with a pre-roll before t = 0; every heli-fcs decodes them into its
onboard estimator (:mod:`fcs.plant_sensing`) and flies on the estimate (the ``ekf`` state source,
the default for a scenario with sensors). The numbers are held against the same scenario, seed and
duration flown in process (:func:`gcs_tools.sim.inprocess.run_inprocess`), the issue's "within 2x
of in-process":

- on ``ekf``: every follower fed every sensor frame (pre-roll + run) and flew every state on the
  estimate; its estimation error against ``ODOMETRY`` (SITL's truth) has an RMS of a few cm, within
  2x of the same follower's in process (position, velocity, attitude);
  the formation error of the world's true states after ``SETTLED_S`` is within 2x of in process;
- on ``--state-source truth``: every follower turns ``HIL_SENSOR`` and ``HIL_GPS`` off, keeps no
  estimator and flies on ``ODOMETRY``, with the formation error of the in-process truth run;
- a ground station hears ``ESTIMATOR_STATUS`` of each follower on ``ekf`` (aligned flags, position
  accuracy, test ratios under the gate) and the rtk receiver in ``GPS_RAW_INT``, none on ``truth``;
- four followers in one heli-fcs on one shared plant connection: each gets and flies on every
  sensor frame of its own.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from fcs.control.sensing import preroll_us
from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import start_fleet
from gcs_tools.sim.inprocess import controller_config, run_inprocess
from gcs_tools.sim.metrics import estimation_metrics, formation_errors
from gcs_tools.sim.world_record import recording_from_world
from heliform.fleet import load_fleet
from heliform.mavlink import heliform_dialect as mavlink
from heliform.scenario import load_scenario
from tests.support import fleet_ports
from tests.support.mavlink_recorder import MavlinkRecorder

M = mavlink
SCENARIO = "paper-rtk"
DURATION_S = 12.0
#: the formation has converged (time to 0.1 m is about 4.8 s): errors are compared after this, s
SETTLED_S = 8.0


def _late_errors(rec) -> tuple[float, float]:
    """RMS over followers and samples, and max, of the true formation error after SETTLED_S, m."""
    e = formation_errors(rec)[rec.t > SETTLED_S]
    return float(np.sqrt(np.mean(e ** 2))), float(e.max())


@pytest.fixture(scope="module")
def inprocess() -> dict:
    """The same scenario, seed and duration in process: late formation errors on the sensors and on the
    truth, and the estimation errors over t > 0 on the sensors (``estimation``)."""
    scenario = load_scenario(SCENARIO)
    runs = {source: run_inprocess(scenario, duration_s=DURATION_S, sensors=profile)
            for source, profile in (("ekf", None), ("truth", "truth"))}
    out: dict = {source: _late_errors(rec) for source, rec in runs.items()}
    out["estimation"] = estimation_metrics(runs["ekf"], after_s=0.0)
    return out


def _fly(tmp_path: Path, fcs_args: list[str]) -> tuple[dict[str, str], str, tuple[float, float], MavlinkRecorder]:
    """Fly the scenario as a lockstep fleet; the followers' logs, the world's log, late formation errors
    and what a ground station on the fleet's GCS port heard."""
    ports = fleet_ports()
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", SCENARIO, speed=0.0, **ports)
    fleet = load_fleet(fleet_path)
    record = tmp_path / "world_record.npz"
    gs = MavlinkRecorder(ports["gcs_port"])
    try:
        with FleetProcesses(tmp_path) as procs:
            world = start_fleet(procs, fleet, fleet_path, ["--duration", str(DURATION_S), "--start", "scenario",
                                                           "--record", str(record)],
                                ["--autostart", "formation", *fcs_args])
            end = time.monotonic() + 900
            while world.process.poll() is None and time.monotonic() < end:
                gs.pump(0.1)
            assert world.process.wait(10) == 0, world.log_path.read_text()[-3000:]
        gs.pump(0.2)
    finally:
        gs.close()
    logs = {r.name: r.log_path.read_text(errors="replace") for r in procs.records if r.name.startswith("fcs")}
    assert sorted(logs) == [f"fcs{i}" for i in fleet.system_ids]
    return logs, world.log_path.read_text(errors="replace"), _late_errors(recording_from_world(fleet, record)), gs


def _from(gs: MavlinkRecorder, kind: str, system_id: int) -> list:
    return [m for m in gs.by_type.get(kind, []) if m.get_srcSystem() == system_id]


def _assert_within_2x(rms: float, peak: float, inprocess: dict, source: str) -> None:
    """The lockstep run's late formation error (RMS and max, m) below twice the in-process run's on ``source``."""
    ref_rms, ref_peak = inprocess[source]
    print(f"formation error after {SETTLED_S} s on {source}: lockstep rms {rms:.4f} max {peak:.4f} m; "
          f"in process rms {ref_rms:.4f} max {ref_peak:.4f} m")
    assert rms < 2.0 * ref_rms, (rms, ref_rms)
    assert peak < 2.0 * ref_peak, (peak, ref_peak)


def _estimation(log: str) -> dict:
    found = re.findall(r"estimation: (\{.*\})", log)
    assert len(found) == 1, log[-3000:]
    return json.loads(found[0])


def test_a_lockstep_fleet_on_rtk_sensors_flies_on_its_estimators_with_cm_errors_within_2x_of_in_process(
        tmp_path: Path, inprocess) -> None:
    logs, _world_log, (rms, peak), gs = _fly(tmp_path, [])
    inner_us = controller_config(load_scenario(SCENARIO), "fmnndo").rates.periods_us()[0]
    frames = (preroll_us(inner_us) + round(DURATION_S * 1e6)) // inner_us  # HIL_SENSOR of pre-roll and run
    ref = inprocess["estimation"]
    for row, (name, log) in enumerate(sorted(logs.items())):
        assert "state source ekf: flying on the onboard estimator (rtk sensors)" in log, log[-2000:]
        est = _estimation(log)
        assert est["aligned"] is True
        assert est["sensors"] == frames, (name, est["sensors"], frames)
        assert est["fixes"] >= 0.9 * DURATION_S * 10  # rtk: 10 Hz
        assert est["rejected"] == 0
        error = est["error"]["after_0s"]
        print(f"{name}: estimation error rms position {error['position_m_rms']:.4f} m, velocity "
              f"{error['velocity_mps_rms']:.4f} m/s, attitude {np.degrees(error['attitude_rad_rms']):.3f} deg; "
              f"in process {ref['position_m_rms_per_vehicle'][row]:.4f} m, "
              f"{ref['velocity_mps_rms_per_vehicle'][row]:.4f} m/s, "
              f"{np.degrees(ref['attitude_rad_rms_per_vehicle'][row]):.3f} deg")
        for key in ("position_m", "velocity_mps", "attitude_rad"):
            assert error[f"{key}_rms"] < 2.0 * ref[f"{key}_rms_per_vehicle"][row], (name, key, error, ref)
        assert error["samples"] >= DURATION_S * 1e6 / inner_us  # every state flown on the estimate
        assert error["position_m_rms"] < 0.03, (name, error)
        assert error["position_m_max"] < 0.08, (name, error)
        assert error["attitude_rad_rms"] < np.radians(2.0), (name, error)
        # the ground station sees the estimator (ESTIMATOR_STATUS) and the rtk receiver (GPS_RAW_INT)
        status = _from(gs, "ESTIMATOR_STATUS", int(name[3:]))
        assert len(status) >= DURATION_S * 2 * 0.9, (name, len(status))
        aligned = [bool(m.flags & M.ESTIMATOR_POS_HORIZ_ABS and m.flags & M.ESTIMATOR_ATTITUDE) for m in status]
        assert aligned.index(True) <= 1 and all(aligned[aligned.index(True):]), (name, [m.flags for m in status])
        assert max(m.pos_horiz_accuracy for m in status[2:]) < 0.05, [m.pos_horiz_accuracy for m in status]
        assert max(max(m.vel_ratio, m.pos_horiz_ratio, m.pos_vert_ratio, m.mag_ratio) for m in status) < 1.0
        fixes = _from(gs, "GPS_RAW_INT", int(name[3:]))
        assert fixes and {m.fix_type for m in fixes} == {M.GPS_FIX_TYPE_RTK_FIXED}, {m.fix_type for m in fixes}
        last = fixes[-1]  # the rtk receiver (heliform/data/sensors.toml): 24 satellites, 1-sigma 16 mm up, 50 mm/s
        assert (last.satellites_visible, last.v_acc, last.vel_acc) == (24, 16, 50), last
    _assert_within_2x(rms, peak, inprocess, "ekf")


def test_a_lockstep_fleet_on_rtk_with_the_truth_source_flies_on_odometry_as_in_process_truth(
        tmp_path: Path, inprocess) -> None:
    logs, world_log, (rms, peak), gs = _fly(tmp_path, ["--state-source", "truth"])
    for name, log in logs.items():
        assert "state source truth: flying on ODOMETRY" in log, log[-2000:]
        assert "estimation:" not in log
        i = int(name[3:])
        assert _from(gs, "ESTIMATOR_STATUS", i) == [] and _from(gs, "ATTITUDE", i)  # no estimator to report
        for msg in ("HIL_SENSOR", "HIL_GPS"):  # the controller asked the world to stop them
            assert re.search(rf"vehicle {i}\b[^\n]*{msg} off at the controller's request", world_log), world_log[-3000:]
    _assert_within_2x(rms, peak, inprocess, "truth")


def test_four_followers_on_one_shared_plant_connection_each_get_and_fly_on_every_sensor_frame_of_their_own(
        tmp_path: Path) -> None:
    duration_s = 4.0
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", SCENARIO, speed=0.0, vehicles_per_process=4,
                                  **fleet_ports())
    fleet = load_fleet(fleet_path)
    with FleetProcesses(tmp_path) as procs:
        world = start_fleet(procs, fleet, fleet_path, ["--duration", str(duration_s), "--start", "scenario"],
                            ["--autostart", "formation"])
        world.process.wait(900)
        assert world.process.returncode == 0, world.log_path.read_text()[-3000:]
    world_log = world.log_path.read_text(errors="replace")
    assert "vehicle 4: controller connected on vehicle 1's connection (shared)" in world_log, world_log[-3000:]
    (log,) = [r.log_path.read_text(errors="replace") for r in procs.records if r.name == "leader+fcs1-4"]
    inner_us = controller_config(load_scenario(SCENARIO), "fmnndo").rates.periods_us()[0]
    frames = (preroll_us(inner_us) + round(duration_s * 1e6)) // inner_us
    found = {int(i): json.loads(text) for i, text in re.findall(r"sys (\d+): estimation: (\{.*\})", log)}
    assert sorted(found) == [1, 2, 3, 4], log[-3000:]
    for i, est in found.items():
        assert (est["sensors"], est["rejected"]) == (frames, 0), (i, est)
        assert est["error"]["after_0s"]["position_m_rms"] < 0.03, (i, est["error"])

"""Flying on sensors in process (docs/theory.md section 19): the followers' controllers read their
estimators' states, the plant integrates the truth.

The RTK run is 20 s of ``paper-rtk`` (the after-15 s metrics need > 15 s), flown once and cached
(``tests.support.sensor_run``); the determinism checks fly 1.5 s.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.support import ROOT, sensor_run

PINNED = json.loads((ROOT / "tests" / "data" / "paper_metrics.json").read_text())


@pytest.fixture(scope="module")
def rtk():
    return sensor_run("paper-rtk", duration_s=20.0)


def test_the_truth_profile_flies_the_pinned_paper_run_bit_for_bit() -> None:
    rec, metrics = sensor_run("paper", sensors="truth")
    assert rec.x_hat is None
    assert rec.info["sensors"] == {"profile": "truth"}
    assert metrics == PINNED["sim"]


def test_rtk_estimates_are_within_two_centimetres_after_fifteen_seconds(rtk) -> None:
    _, m = rtk
    e = m["estimation"]
    assert e["profile"] == "rtk"
    assert e["position_m_rms"] < 0.02
    assert e["velocity_mps_rms"] < 0.05
    assert len(e["position_m_rms_per_vehicle"]) == 4


def test_rtk_attitude_estimate_stays_within_half_a_degree_after_fifteen_seconds(rtk) -> None:
    _, m = rtk
    assert m["estimation"]["attitude_rad_max"] < math.radians(0.5)  # measured 0.44 deg


def test_rtk_attitude_estimation_error_rms_is_below_half_a_degree(rtk) -> None:
    _, m = rtk
    # measured 0.19 deg: the hard iron is a state of the filter (docs/theory.md section 19)
    assert m["estimation"]["attitude_rad_rms"] < math.radians(0.5)


def test_rtk_formation_error_against_the_truth_meets_the_targets(rtk) -> None:
    _, m = rtk
    assert m["formation_error_max_after_15s_m"] < 0.1
    assert m["formation_error_rms_after_15s_m"] < 0.03
    assert m["estimation"]["formation_error_estimated_max_after_15s_m"] < 0.1


def test_rtk_inputs_stay_within_limits_and_chattering_is_reported(rtk) -> None:
    _, m = rtk
    assert m["inputs_within_limits"]
    assert m["chattering_a_rad"] < 0.012
    assert m["chattering_b_rad"] < 0.005
    assert m["chattering_T_T_N"] < 0.1


def test_rtk_innovations_pass_their_gates(rtk) -> None:
    _, m = rtk
    e = m["estimation"]
    assert set(e["test_ratio_max"]) == {"pos_horiz", "pos_vert", "vel", "hgt", "mag"}
    assert 0.0 < max(e["test_ratio_max"].values()) < 1.0
    assert e["innovations_rejected"] == {"baro": 0, "gnss_pos": 0, "gnss_vel": 0, "mag": 0}


def test_the_same_seed_gives_the_same_estimates_and_another_seed_other_ones() -> None:
    rec_a, m_a = sensor_run("paper-rtk", duration_s=1.5)
    rec_b, m_b = sensor_run("paper-rtk", duration_s=1.5, seed=1)  # the scenario's seed, given explicitly
    rec_c, _ = sensor_run("paper-rtk", duration_s=1.5, seed=2)
    assert m_a == m_b
    np.testing.assert_array_equal(rec_a.x_hat, rec_b.x_hat)
    np.testing.assert_array_equal(rec_a.x, rec_b.x)
    assert not np.array_equal(rec_a.x_hat, rec_c.x_hat)


def test_the_controllers_fly_on_the_estimates_not_on_the_truth() -> None:
    truth, _ = sensor_run("paper", sensors="truth", duration_s=1.5)
    rtk, _ = sensor_run("paper", sensors="rtk", duration_s=1.5)
    assert rtk.info["sensors"]["profile"] == "rtk"
    np.testing.assert_array_equal(truth.x[0], rtk.x[0])  # the same start
    assert not np.array_equal(truth.u, rtk.u)
    # aligned in the pre-roll: the first estimate is within a few centimetres and two degrees of the start
    assert np.abs(rtk.x_hat[0, :, 0:3] - rtk.x[0, :, 0:3]).max() < 0.05
    assert np.abs(rtk.x_hat[0, :, 6:9] - rtk.x[0, :, 6:9]).max() < math.radians(2.0)

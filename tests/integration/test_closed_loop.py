"""Theory section 10 items 9-13 and the issue's scenario checks, on the in-process fleet.

Sliding-mode loops amplify round-off (a 1e-9 m change of one initial coordinate moves the
steady-state maximum by 20-30 %, theory 13), so the bounds below keep that margin and
implementations are compared by settle times and steady-state bounds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.support import scenario_run


@pytest.fixture(scope="module")
def paper():
    return scenario_run("paper")


def test_paper_formation_error_after_fifteen_seconds_is_below_a_millimetre(paper) -> None:
    _, m = paper
    assert m["formation_error_max_after_15s_m"] < 1e-3


def test_paper_formation_converges_to_ten_centimetres_within_five_seconds(paper) -> None:
    _, m = paper
    assert m["time_to_0p1m_s"] <= 5.0
    assert m["time_to_0p02m_s"] <= 6.0


def test_paper_starts_from_initial_errors_up_to_3p8_metres(paper) -> None:
    from gcs_tools.sim.metrics import formation_errors

    rec, _ = paper
    np.testing.assert_allclose(formation_errors(rec)[0], [1.5, 2.25, 3.0, 3.75], rtol=1e-12)


def test_paper_attitude_tracks_its_command_after_fifteen_seconds(paper) -> None:
    _, m = paper
    assert m["attitude_error_max_after_15s_rad"] < 0.02


def test_paper_inputs_stay_within_the_airframe_limits(paper) -> None:
    _, m = paper
    assert m["inputs_within_limits"]
    low, high = m["input_ranges"]["T_M_N"]
    assert low > 20.0 and high < 100.0


def test_paper_chattering_is_within_the_per_step_budget(paper) -> None:
    _, m = paper
    assert m["chattering_a_rad"] < 0.01
    assert m["chattering_b_rad"] < 0.005
    assert m["chattering_T_T_N"] < 0.05


def test_paper_disturbance_estimates_overlay_the_true_disturbances(paper) -> None:
    _, m = paper
    # 50 ms running means over t in [10, 12] s (theory 9.3 at 1 kHz: 0.044 and 0.14; here 200 and 500 Hz)
    assert m["outer_disturbance_estimation_error_max_10_12s"] < 0.3
    assert m["inner_disturbance_estimation_error_max_10_12s"] < 0.5
    assert m["outer_disturbance_estimation_error_rms"] < 0.1


def test_without_observer_the_steady_error_is_half_a_metre_and_the_observer_is_1000x_better(paper) -> None:
    _, with_observer = paper
    _, without = scenario_run("paper", "no-observer")
    assert without["formation_error_max_after_15s_m"] >= 0.5
    assert without["formation_error_max_after_15s_m"] >= 1000 * with_observer["formation_error_max_after_15s_m"]


def test_pid_baseline_is_at_least_ten_times_worse_than_fmnndo_on_the_paper_scenario(paper) -> None:
    _, fmnndo = paper
    _, pid = scenario_run("paper", "pid")
    assert pid["formation_error_max_after_15s_m"] >= 10 * fmnndo["formation_error_max_after_15s_m"]
    assert pid["formation_error_max_after_15s_m"] < 0.05  # a fair baseline still flies the formation
    assert pid["inputs_within_limits"]


def test_network_off_flies_the_paper_scenario_about_as_well(paper) -> None:
    _, fmnndo = paper
    _, no_nn = scenario_run("paper", "no-nn")
    assert no_nn["formation_error_max_after_15s_m"] < 1e-3
    assert no_nn["time_to_0p1m_s"] == pytest.approx(fmnndo["time_to_0p1m_s"], rel=0.05)


def test_a_two_millisecond_plant_step_reproduces_the_settle_times_within_five_percent(paper) -> None:
    from heliform.controller import Rates

    _, fine = paper
    _, coarse = scenario_run("paper", overrides=(("rates", Rates(500.0, 250.0, 500.0)),), plant_rate_hz=500.0)
    assert coarse["time_to_0p1m_s"] == pytest.approx(fine["time_to_0p1m_s"], rel=0.05)
    assert coarse["time_to_0p02m_s"] == pytest.approx(fine["time_to_0p02m_s"], rel=0.05)
    assert coarse["formation_error_max_after_15s_m"] < 1e-3


def test_filter_bound_below_the_command_jerk_fails_the_scenario(paper) -> None:
    # theory 7.4 saw L = 20 fail with its gains; with the fresh-order retune L = 20 still flies and
    # L = 10 is the bound that fails (docs/theory.md, deviations).
    _, ok = paper
    _, bad = scenario_run("paper", overrides=(("filter_L", (10.0, 10.0, 10.0)),))
    assert ok["formation_error_max_after_15s_m"] < 1e-3
    assert bad["formation_error_max_after_15s_m"] > 0.1
    assert bad["time_to_0p02m_s"] is None


def test_turbulence_fmnndo_rms_error_is_at_least_one_and_a_half_times_lower_than_pid() -> None:
    _, fmnndo = scenario_run("turbulence")
    _, pid = scenario_run("turbulence", "pid")
    assert pid["formation_error_rms_after_15s_m"] >= 1.5 * fmnndo["formation_error_rms_after_15s_m"]


def _static_theory_gains() -> tuple:
    """The static gains of theory 5.5/6.2/8 that turbulence and gusty flew before the adaptive default (theory 13.3,
    17.1: a documented option), with the adaptation off."""
    from heliform.controller_config import load_controller_config

    reference = load_controller_config()
    outer = dataclasses.replace(reference.outer_nftsm, c2=1.0, k2=0.8)
    observer = dataclasses.replace(reference.outer_observer, k1=3.0, k2=6.0, k3=3.0, adapt_rate=0.0, adapt_leak=0.0,
                                   adapt_max=1.0)
    inner = dataclasses.replace(reference.inner_nftsm, c2=0.04, gamma2=1.25, k1=12.0)
    return (("outer_nftsm", outer), ("outer_observer", observer), ("inner_nftsm", inner), ("filter_scale_max", 1.0))


def test_gusty_pid_does_as_well_or_better_than_fmnndo_with_the_static_theory_gains() -> None:
    # theory 13.3: the gust's rate exceeds the static observer's switching gain; PID / FMNNDO ~ 0.8-1.0
    _, fmnndo = scenario_run("gusty", overrides=_static_theory_gains())
    _, pid = scenario_run("gusty", "pid")
    ratio = pid["formation_error_rms_after_15s_m"] / fmnndo["formation_error_rms_after_15s_m"]
    assert 0.3 < ratio < 1.2


def test_gusty_retune_with_a_faster_filter_and_a_larger_switching_gain_beats_pid() -> None:
    # The gust's rate exceeds the observer's switching gain: raise it (k2 = 12, k1 = 1.5 sqrt(k2)) and
    # let the filter follow the faster command (L = 150), at the cost of ~2x the chattering budget.
    from fcs.control.fmnndo import ObserverGains

    observer = ObserverGains(k1=5.2, k2=12.0, k3=3.0, Gamma=2.0)  # static: no adaptation
    overrides = dict(_static_theory_gains())
    overrides.update(filter_L=(150.0, 150.0, 150.0), outer_observer=observer)
    _, retuned = scenario_run("gusty", overrides=tuple(overrides.items()))
    _, pid = scenario_run("gusty", "pid")
    assert pid["formation_error_rms_after_15s_m"] >= 2.0 * retuned["formation_error_rms_after_15s_m"]
    assert retuned["inputs_within_limits"]


def test_drag_network_beats_no_network_by_one_and_a_half_times() -> None:
    _, fmnndo = scenario_run("drag")
    _, no_nn = scenario_run("drag", "no-nn")
    assert no_nn["formation_error_max_after_15s_m"] >= 1.5 * fmnndo["formation_error_max_after_15s_m"]


@pytest.mark.parametrize("name", ["reshape", "figure8"])
def test_other_scenarios_end_in_formation_within_limits(name: str) -> None:
    _, m = scenario_run(name)
    assert m["formation_error_final_m"] < 0.05
    assert m["inputs_within_limits"]


def test_same_scenario_and_seed_give_bit_identical_runs() -> None:
    from gcs_tools.sim.inprocess import run_inprocess
    from heliform.scenario import load_scenario

    scenario = load_scenario("turbulence")
    a = run_inprocess(scenario, duration_s=3.0, seed=7)
    b = run_inprocess(scenario, duration_s=3.0, seed=7)
    c = run_inprocess(scenario, duration_s=3.0, seed=8)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert not np.array_equal(a.x, c.x)


def test_controller_config_rejects_rates_that_do_not_divide_the_plant_step() -> None:
    from gcs_tools.sim.inprocess import controller_config, run_inprocess
    from heliform.config import ConfigError
    from heliform.controller import Rates
    from heliform.scenario import load_scenario

    scenario = load_scenario("paper")
    config = dataclasses.replace(controller_config(scenario, "fmnndo"), rates=Rates(400.0, 200.0, 400.0))
    with pytest.raises(ConfigError, match="inner_hz"):
        run_inprocess(scenario, config=config, duration_s=0.1)  # 2500 us is not a multiple of 1000 us


def test_the_default_configuration_flies_paper_below_a_millimetre_within_the_chattering_budget(paper) -> None:
    from heliform.controller_config import load_controller_config

    assert load_controller_config().outer_observer.adaptive  # theory 5.7 / 17.1: the adaptive gain is the default
    _, m = paper
    assert m["formation_error_max_after_15s_m"] < 1e-3
    assert m["chattering_a_rad"] < 0.01 and m["chattering_b_rad"] < 0.005 and m["chattering_T_T_N"] < 0.05
    assert m["inputs_within_limits"]


def test_the_default_configuration_beats_pid_by_two_times_on_gusty() -> None:
    _, fmnndo = scenario_run("gusty")
    _, pid = scenario_run("gusty", "pid")
    assert pid["formation_error_rms_after_15s_m"] >= 2.0 * fmnndo["formation_error_rms_after_15s_m"]
    assert fmnndo["inputs_within_limits"]

"""Disturbance models (sitl.disturbances, sitl.shaping): values, statistics, seeds, configuration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.signal import welch

from heliform.config import ConfigError, Table
from sitl.disturbances import (
    DisturbanceSample,
    DrydenTurbulence,
    FilteredNoise,
    OneCosineGust,
    PaperGust,
    PaperTorque,
    SteadyWind,
    Sum,
    disturbance_from_table,
    dryden_parameters,
    dryden_psd,
)
from sitl.shaping import discretize_noise

N = 4
P0 = np.zeros((N, 3))


def series(d, n_steps: int, dt: float, field: str, n: int = N) -> np.ndarray:
    """(n_steps, n, 3) samples of one field at t = k dt."""
    p = np.zeros((n, 3))
    out = np.empty((n_steps, n, 3))
    for k in range(n_steps):
        out[k] = getattr(d.sample(k * dt, p, p), field)
    return out


@pytest.mark.parametrize("t", [0.0, 1.3, 17.25])
def test_paper_gust_matches_theory_9_2_per_vehicle_index(t):
    s = PaperGust().sample(t, P0, P0)
    for row in range(N):
        i = row + 1
        expected = [0.5 * math.sin(0.4 * t + i), 0.4 * math.cos(0.3 * t + 0.5 * i), 0.3 * math.sin(0.5 * t)]
        np.testing.assert_allclose(s.acc_ned[row], expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(s.tau_b, 0.0)
    np.testing.assert_array_equal(s.wind_ned, 0.0)


@pytest.mark.parametrize("t", [0.0, 2.2, 29.9])
def test_paper_torque_matches_theory_9_2_per_vehicle_index(t):
    s = PaperTorque(scale=2.0).sample(t, P0, P0)
    for row in range(N):
        i = row + 1
        expected = [0.2 * math.sin(t + i), 0.2 * math.cos(0.8 * t), 0.1 * math.sin(0.5 * t)]
        np.testing.assert_allclose(s.tau_b[row], expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(s.acc_ned, 0.0)


@pytest.mark.parametrize(
    ("t", "fraction"),
    [(19.99, 0.0), (20.0, 0.0), (20.5, 0.5), (21.0, 1.0), (21.5, 0.5), (22.0, 0.0), (22.01, 0.0)],
)
def test_one_cosine_gust_rises_to_its_amplitude_at_mid_duration(t, fraction):
    gust = OneCosineGust([3.0, 0.0, -1.0], start_s=20.0, duration_s=2.0)
    s = gust.sample(t, P0, P0)
    np.testing.assert_allclose(s.acc_ned, np.tile([3.0 * fraction, 0.0, -fraction], (N, 1)), atol=1e-12)
    np.testing.assert_allclose(gust.value(t), [3.0 * fraction, 0.0, -fraction], atol=1e-12)


def test_one_cosine_gust_as_wind_and_steady_wind_add_up_in_wind():
    d = Sum([SteadyWind([2.0, -1.0, 0.0]), OneCosineGust([0.0, 4.0, 0.0], 1.0, 2.0, quantity="wind")])
    s = d.sample(2.0, P0, P0)
    np.testing.assert_allclose(s.wind_ned, np.tile([2.0, 3.0, 0.0], (N, 1)), atol=1e-12)
    np.testing.assert_array_equal(s.acc_ned, 0.0)
    assert d.makes_wind
    assert not Sum([PaperGust()]).makes_wind


def test_sum_adds_its_components_and_an_empty_sum_is_zero():
    t = 3.7
    total = Sum([PaperGust(), PaperTorque(), PaperGust(scale=0.5)]).sample(t, P0, P0)
    gust = PaperGust().sample(t, P0, P0).copy()
    torque = PaperTorque().sample(t, P0, P0).copy()
    np.testing.assert_allclose(total.acc_ned, 1.5 * gust.acc_ned, atol=1e-15)
    np.testing.assert_allclose(total.tau_b, torque.tau_b, atol=1e-15)
    empty = Sum([]).sample(t, P0, P0)
    assert not (empty.acc_ned.any() or empty.tau_b.any() or empty.wind_ned.any())


def test_sample_into_a_given_buffer_leaves_the_default_buffer_alone():
    d = PaperGust()
    own = d.sample(1.0, P0, P0)
    kept = own.acc_ned.copy()
    mine = DisturbanceSample.zeros(N)
    d.sample(5.0, P0, P0, out=mine)
    np.testing.assert_array_equal(own.acc_ned, kept)
    assert not np.array_equal(mine.acc_ned, kept)


# -- shaping filters ---------------------------------------------------------------------------------
def test_exact_discretisation_composes_ten_small_steps_into_one_large():
    A = np.array([[0.0, 1.0], [-4.0, -2.0]])
    B = np.array([[0.0], [4.0]])
    Ad1, Qd1 = discretize_noise(A, B, 1e-3)
    Ad10, Qd10 = discretize_noise(A, B, 1e-2)
    Q = np.zeros((2, 2))
    for _ in range(10):
        Q = Ad1 @ Q @ Ad1.T + Qd1
    np.testing.assert_allclose(np.linalg.matrix_power(Ad1, 10), Ad10, rtol=0, atol=1e-13)
    np.testing.assert_allclose(Q, Qd10, rtol=1e-10, atol=0)


@pytest.mark.parametrize("quantity", ["acceleration", "torque"])
@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_filtered_noise_has_exactly_its_stationary_rms_and_integral_time_scale(quantity, dt):
    rms = [1.0, 1.0, 0.5] if quantity == "acceleration" else [0.1, 0.1, 0.05]
    d = FilteredNoise(rms, 1.5, N, dt=dt, seed=1, quantity=quantity)
    np.testing.assert_allclose(d.stationary_rms(), rms, rtol=1e-12)
    f = d.filter
    var = f.output_variance()
    # sum_k C Ad^k P C^T = C (I - Ad)^-1 P C^T; trapezoidal integral of the autocorrelation
    total = np.einsum("ps,st,pt->p", f.C, np.linalg.solve(np.eye(6) - f.Ad, f.P), f.C)
    integral_time = dt * (total / var - 0.5)
    np.testing.assert_allclose(integral_time, 1.5, rtol=1e-4)


def test_filtered_noise_sample_rms_matches_its_target():
    dt, n_steps, n = 0.01, 30_000, 16
    d = FilteredNoise([1.0, 1.0, 0.5], 1.5, n, dt=dt, seed=11)
    y = series(d, n_steps, dt, "acc_ned", n)
    measured = np.sqrt((y**2).mean(axis=(0, 1)))
    # 300 s x 16 vehicles of a process with 1.5 s integral scale: ~1.5 % standard error
    np.testing.assert_allclose(measured, [1.0, 1.0, 0.5], rtol=0.05)
    assert np.abs(y.mean(axis=(0, 1))).max() < 0.1


def test_dryden_scales_and_intensities_follow_mil_f_8785c_low_altitude():
    p = dryden_parameters(altitude_m=50 * 0.3048, wind20_mps=15 * 0.514444)
    base = 0.177 + 0.000823 * 50
    assert abs(p["L_w_m"] - 50 * 0.3048) < 1e-12
    assert abs(p["L_u_m"] - 50 / base**1.2 * 0.3048) < 1e-9
    assert p["L_v_m"] == p["L_u_m"]
    assert abs(p["sigma_w_mps"] - 0.1 * 15 * 0.514444) < 1e-12
    assert abs(p["sigma_u_mps"] - p["sigma_w_mps"] / base**0.4) < 1e-12
    # the PSD formulas integrate to sigma^2
    f = np.linspace(0.0, 2000.0, 2_000_001)
    for axis in "uvw":
        integral = np.trapezoid(dryden_psd(f, 1.3, 20.0, 5.0, axis), f)
        assert abs(integral / 1.3**2 - 1.0) < 1e-3


def aliased(psd, f: np.ndarray, fs: float) -> np.ndarray:
    """One-sided PSD of the sampled process: the continuous one folded at the Nyquist frequency."""
    return sum(psd(np.abs(f + k * fs)) for k in range(-200, 201))


def test_dryden_output_spectrum_and_rms_match_the_target():
    dt, n_steps, n, V = 0.01, 40_000, 8, 10.0
    d = DrydenTurbulence(n, dt=dt, seed=3, altitude_m=5.0, wind20_mps=7.7, airspeed_mps=V)
    y = series(d, n_steps, dt, "wind_ned", n)
    assert np.count_nonzero(y) == y.size
    sigmas = [d.params[f"sigma_{c}_mps"] for c in "uvw"]
    np.testing.assert_allclose(d.stationary_rms(), sigmas, rtol=1e-12)
    np.testing.assert_allclose(np.sqrt((y**2).mean(axis=(0, 1))), sigmas, rtol=0.05)
    edges = [0.1, 0.3, 1.0, 3.0, 10.0, 30.0]
    for ax, c in enumerate("uvw"):
        f, P = welch(y[:, :, ax], fs=1.0 / dt, nperseg=4096, axis=0)
        P = P.mean(axis=1)
        L, s = d.params[f"L_{c}_m"], d.params[f"sigma_{c}_mps"]
        target = aliased(lambda fr, s=s, L=L, c=c: dryden_psd(fr, s, L, V, c), f, 1.0 / dt)
        for lo, hi in itertools.pairwise(edges):
            band = (f >= lo) & (f < hi)
            ratio = P[band].mean() / target[band].mean()
            # 400 s x 8 vehicles, Welch segments of 41 s: band averages within +-15 %
            assert abs(ratio - 1.0) < 0.15, (c, lo, hi, ratio)


def test_dryden_components_are_rotated_to_the_heading():
    north = DrydenTurbulence(2, dt=0.01, seed=5, heading_rad=0.0)
    east = DrydenTurbulence(2, dt=0.01, seed=5, heading_rad=math.pi / 2)
    p = np.zeros((2, 3))
    for k in range(50):
        a = north.sample(k * 0.01, p, p).wind_ned.copy()
        b = east.sample(k * 0.01, p, p).wind_ned
    np.testing.assert_allclose(b, np.c_[-a[:, 1], a[:, 0], a[:, 2]], atol=1e-12)


@pytest.mark.parametrize(
    "make",
    [
        lambda seed: FilteredNoise([1.0, 1.0, 0.5], 1.5, N, dt=1e-3, seed=seed),
        lambda seed: DrydenTurbulence(N, dt=1e-3, seed=seed),
    ],
    ids=["filtered_noise", "dryden"],
)
def test_same_seed_gives_the_same_sequence_and_another_seed_another(make):
    field = "acc_ned" if isinstance(make(0), FilteredNoise) else "wind_ned"
    a, b, c = (series(make(s), 2500, 1e-3, field) for s in (42, 42, 43))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_vehicle_streams_do_not_depend_on_the_fleet_size():
    two = series(FilteredNoise([1.0, 1.0, 0.5], 1.5, 2, seed=9), 300, 1e-3, "acc_ned", 2)
    five = series(FilteredNoise([1.0, 1.0, 0.5], 1.5, 5, seed=9), 300, 1e-3, "acc_ned", 5)
    np.testing.assert_array_equal(two, five[:, :2])


def test_stochastic_sample_is_repeatable_at_one_time_and_cannot_go_back():
    d = FilteredNoise([1.0, 1.0, 0.5], 1.5, N, dt=1e-3, seed=2)
    d.sample(0.0, P0, P0)
    first = d.sample(0.005, P0, P0).acc_ned.copy()
    again = d.sample(0.005, P0, P0).acc_ned
    np.testing.assert_array_equal(first, again)
    with pytest.raises(ValueError, match="cannot go back"):
        d.sample(0.002, P0, P0)


def test_stochastic_model_refuses_a_plant_with_another_step_or_size():
    d = Sum([PaperGust(), FilteredNoise([1.0, 1.0, 0.5], 1.5, N, dt=1e-3)])
    d.check_step(1e-3, N)
    with pytest.raises(ValueError, match=r"step of 0\.001 s"):
        d.check_step(2e-3, N)
    with pytest.raises(ValueError, match="4 vehicles"):
        d.check_step(1e-3, 3)


# -- configuration -------------------------------------------------------------------------------------
SCENARIO = """\
[[disturbance]]
type = "paper_gust"
[[disturbance]]
type = "paper_torque"
scale = 2.0
[[disturbance]]
type = "filtered_noise"
quantity = "acceleration"
rms = [1.0, 1.0, 0.5]
time_scale_s = 1.5
[[disturbance]]
type = "filtered_noise"
quantity = "torque"
rms = [0.1, 0.1, 0.05]
time_scale_s = 1.5
[[disturbance]]
type = "one_cosine"
quantity = "acceleration"
start_s = 20.0
duration_s = 2.0
amplitude = [3.0, 0.0, 0.0]
[[disturbance]]
type = "dryden"
altitude_m = 20.0
wind20_mps = 7.7
[[disturbance]]
type = "steady_wind"
wind_ned_mps = [3.0, 0.0, 0.0]
"""


def test_disturbance_from_table_builds_the_components_in_file_order():
    d = disturbance_from_table(Table.from_text(SCENARIO, "scenario.toml"), N, seed=1)
    kinds = [type(c).__name__ for c in d.components]
    assert kinds == [
        "PaperGust",
        "PaperTorque",
        "FilteredNoise",
        "FilteredNoise",
        "OneCosineGust",
        "DrydenTurbulence",
        "SteadyWind",
    ]
    assert d.components[1].scale == 2.0
    np.testing.assert_allclose(d.components[3].stationary_rms(), [0.1, 0.1, 0.05], rtol=1e-12)
    assert d.components[3].quantity == "torque"
    s = d.sample(21.0, P0, P0)
    gust_only = PaperGust().sample(21.0, P0, P0).acc_ned[:, 0] + 3.0
    assert np.abs(s.acc_ned[:, 0] - gust_only).max() < 5.0  # noise of 1 m/s^2 RMS on top
    assert np.all(s.wind_ned[:, 0] != 3.0)  # Dryden on top of the steady wind


def test_disturbance_from_table_is_deterministic_in_its_seed():
    def run(seed: int) -> np.ndarray:
        d = disturbance_from_table(Table.from_text(SCENARIO, "s.toml"), N, seed=seed)
        return np.array([d.sample(k * 1e-3, P0, P0).acc_ned.copy() for k in range(300)])

    np.testing.assert_array_equal(run(5), run(5))
    assert np.abs(run(5) - run(6)).max() > 0.01


@pytest.mark.parametrize(
    ("text", "field", "line", "problem"),
    [
        ('[[disturbance]]\ntype = "hurricane"\n', "disturbance[0].type", 2, "must be one of"),
        ('[[disturbance]]\ntype = "paper_gust"\nscael = 2.0\n', "disturbance[0].scael", 3, "unknown field"),
        (
            '[[disturbance]]\ntype = "paper_gust"\n[[disturbance]]\ntype = "filtered_noise"\n'
            'quantity = "acceleration"\nrms = [1.0, 1.0]\ntime_scale_s = 1.5\n',
            "disturbance[1].rms",
            6,
            "expected 3",
        ),
        (
            '[[disturbance]]\ntype = "filtered_noise"\nquantity = "acceleration"\nrms = [1.0, 1.0, 0.5]\n'
            "time_scale_s = -1.5\n",
            "disturbance[0].time_scale_s",
            5,
            "must be > 0",
        ),
        (
            '[[disturbance]]\ntype = "one_cosine"\nquantity = "speed"\nstart_s = 1.0\nduration_s = 1.0\n'
            "amplitude = [1.0, 0.0, 0.0]\n",
            "disturbance[0].quantity",
            3,
            "must be one of",
        ),
        ('[[disturbance]]\ntype = "steady_wind"\n', "disturbance[0].wind_ned_mps", 1, "missing"),
    ],
)
def test_disturbance_from_table_names_the_bad_field_and_its_line(text, field, line, problem):
    with pytest.raises(ConfigError) as err:
        disturbance_from_table(Table.from_text(text, "bad.toml"), N, seed=0)
    assert err.value.field == field
    assert err.value.line == line
    assert problem in err.value.message
    assert str(err.value).startswith(f"bad.toml:{line}: {field}: ")

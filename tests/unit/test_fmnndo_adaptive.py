"""Theory 5.7: the adaptive switching gain of the FMNNDO, its guards and the filter bound that follows it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fcs.control.fmnndo import N_STATE, S_ADAPT, Fmnndo, ObserverGains, adapt_scale, fmnndo_correct, fmnndo_predict
from fcs.control.levant import follow_bound
from fcs.control.rbf import RbfNetwork
from heliform.config import ConfigError, Table
from heliform.controller_config import load_controller_config

DT = 5e-3  # the outer loop's period at 200 Hz, s
ADAPTIVE = ObserverGains(k1=1.34, k2=1.0, k3=3.0, adapt_rate=20.0, adapt_leak=2.0, adapt_band=1e-3, adapt_max=12.0)


def ramp_run(gains: ObserverGains, duration_s: float = 10.0, correct=fmnndo_correct, predict=fmnndo_predict):
    """x2' = D with D_x ramping at 10 m/s^3 over t = 2-3 s, constant otherwise; the observer alone.

    Returns the times, the gain scale ell and |D_x - D_hat_x| per sample.
    """
    obs = Fmnndo(gains, RbfNetwork(), DT)
    x2, D = np.zeros(3), np.zeros(3)
    steps = round(duration_s / DT)
    t = np.arange(steps) * DT
    scale, error = np.empty(steps), np.empty(steps)
    xi = np.zeros(6)
    for k in range(steps):
        correct(obs.state, obs.W, obs.h, x2, xi, obs.centres, obs.inv_two_b2, obs.gains_vec, DT, obs.d_hat)
        error[k] = abs(D[0] - obs.d_hat[0])
        predict(obs.state, np.zeros(3), obs.d_hat, obs.gains_vec, DT)
        scale[k] = 1.0 + obs.state[S_ADAPT]
        x2 = x2 + DT * D
        D[0] += DT * (10.0 if 2.0 <= t[k] < 3.0 else 0.0)
    return t, scale, error


def test_one_adaptation_step_grows_by_rate_dt_outside_the_band_and_leaks_by_leak_dt_inside() -> None:
    g = ADAPTIVE.vector()
    assert adapt_scale(0.0, 2e-3, g, 0.01) == pytest.approx(0.2)        # 20 1/s x 0.01 s
    assert adapt_scale(0.2, 5e-4, g, 0.01) == pytest.approx(0.18)       # 2 1/s x 0.01 s back
    assert adapt_scale(0.01, 5e-4, g, 0.01) == 0.0                      # never below ell = 1
    assert adapt_scale(10.9, 1.0, g, 0.01) == pytest.approx(11.0)       # capped at adapt_max - 1
    off = dataclasses.replace(ADAPTIVE, adapt_rate=0.0).vector()
    assert adapt_scale(3.0, 1.0, off, 0.01) == 0.0                      # off: ell = 1 always


def test_gain_grows_to_at_least_ten_under_a_disturbance_rate_step_and_leaks_back_to_one_within_eight_seconds() -> None:
    t, scale, _ = ramp_run(ADAPTIVE)
    assert np.all(scale[t < 2.0] == 1.0)                 # calm: the gain stays at its floor
    assert scale[(t >= 2.0) & (t < 3.2)].max() >= 10.0   # the 10 m/s^3 ramp exceeds k2 = 1: it grows
    assert scale[t > 3.5].max() < scale.max()            # inside the band it leaks back...
    assert scale[-1] == 1.0                              # ...to ell = 1 by t = 10 s (11 / 2 1/s = 5.5 s)
    back = t[(t > 3.0) & (scale == 1.0)][0]
    assert 6.0 < back < 11.0


def test_adaptive_observer_tracks_the_ramped_disturbance_ten_times_better_than_the_static_one() -> None:
    t, _, adaptive = ramp_run(ADAPTIVE)
    _, _, static = ramp_run(dataclasses.replace(ADAPTIVE, adapt_rate=0.0))
    window = (t > 3.5) & (t < 4.0)  # half a second after the ramp ends
    assert adaptive[window].max() < 0.05
    assert static[window].max() > 10 * adaptive[window].max()


def test_scalar_sliding_the_error_enters_the_band_and_stays_there_after_the_ramp() -> None:
    obs = Fmnndo(ADAPTIVE, RbfNetwork(), DT)
    x2, D = np.zeros(3), np.zeros(3)
    inside = []
    for k in range(round(8.0 / DT)):
        t = k * DT
        obs.correct(x2, np.zeros(6))
        obs.predict(np.zeros(3))
        inside.append((t, float(np.linalg.norm(obs.e))))
        x2 = x2 + DT * D
        D[0] += DT * (10.0 if 2.0 <= t < 3.0 else 0.0)
    late = [e for t, e in inside if t > 3.5]
    assert max(late) < ADAPTIVE.adapt_band  # sliding inside the band once the gain is high enough


def test_compiled_and_python_kernels_give_the_same_adaptive_run() -> None:
    compiled = ramp_run(ADAPTIVE, 4.0)
    plain = ramp_run(ADAPTIVE, 4.0, getattr(fmnndo_correct, "py_func", fmnndo_correct),
                     getattr(fmnndo_predict, "py_func", fmnndo_predict))
    np.testing.assert_allclose(plain[1], compiled[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(plain[2], compiled[2], rtol=0, atol=1e-9)


def test_a_zeroed_state_is_the_unadapted_observer_with_scale_one() -> None:
    obs = Fmnndo(ADAPTIVE, RbfNetwork(), DT)
    assert obs.state.shape == (N_STATE,) and obs.gain_scale == 1.0
    obs.state[S_ADAPT] = 4.0
    obs.reset()
    assert obs.gain_scale == 1.0


@pytest.mark.parametrize(("changes", "needle"), [
    ({"adapt_max": 0.5}, "adapt_max = 0.5: must be >= 1"),
    ({"adapt_rate": -1.0}, "adapt_rate = -1.0: must be >= 0"),
    ({"adapt_leak": float("nan")}, "adapt_leak = nan"),
    ({"adapt_band": 0.0}, "adapt_band = 0.0: must be > 0"),
])
def test_adaptive_gain_guards_reject_bad_values_at_start_up(changes: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        dataclasses.replace(ADAPTIVE, **changes)


def test_toml_adaptive_fields_are_read_and_a_bad_one_is_named_with_its_line() -> None:
    text = "[outer.observer]\nadapt_rate = 20.0\nadapt_leak = 2.0\nadapt_band = 0.01\nadapt_max = 12.0\n"
    config = load_controller_config(Table.from_text(text, source="t.toml"))
    assert (config.outer_observer.adapt_rate, config.outer_observer.adapt_max) == (20.0, 12.0)
    assert config.outer_observer.adaptive and not config.inner_observer.adaptive
    bad = Table.from_text("[outer.observer]\nadapt_rate = 20.0\nadapt_max = 0.5\n", source="t.toml")
    with pytest.raises(ConfigError, match=r"t\.toml:3: outer\.observer\.adapt_max"):
        load_controller_config(bad)
    with pytest.raises(ConfigError, match="scale_max"):
        load_controller_config(Table.from_text("[filter]\nscale_max = 0.9\n", source="t.toml"))


def test_the_default_controller_adapts_the_outer_observer_only_and_its_filter_bound_follows() -> None:
    config = load_controller_config()  # theory 5.7 / 17.1: the Optuna study's best trial
    o = config.outer_observer
    assert o.adaptive and not config.inner_observer.adaptive
    assert (o.adapt_rate, o.adapt_leak, o.adapt_band, o.adapt_max) == (66.0, 19.0, 0.0102, 12.1)
    assert config.filter_scale_max == 3.85 and config.filter_follows_gain


def test_filter_bound_follows_the_gain_fraction_linearly_and_clamps_to_its_range() -> None:
    L = np.zeros(3)
    low, high = np.full(3, 50.0), np.full(3, 150.0)
    follow_bound(L, low, high, 0.25)
    np.testing.assert_allclose(L, 75.0)
    follow_bound(L, low, high, 1.5)
    np.testing.assert_allclose(L, 150.0)
    follow_bound(L, low, high, -0.1)
    np.testing.assert_allclose(L, 50.0)

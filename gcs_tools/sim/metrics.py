"""The numbers of a run report, computed from a :class:`gcs_tools.sim.inprocess.Recording`.

Definitions (also in ``docs/report.md``):

- formation error of follower i: ``|p_i - delta_i - p_0|`` at every plant sample;
  ``formation_error_max_after_15s_m`` is its maximum over followers and t > 15 s,
  ``formation_error_rms_after_15s_m`` the RMS over followers and t > 15 s;
- ``time_to_0p1m_s`` / ``time_to_0p02m_s``: the time after which the maximum over followers
  stays below the bound until the end (0 if never above, null if above at the end);
- ``attitude_error_max_after_15s_rad``: max over followers, axes and inner samples after 15 s
  of ``|Theta - Theta_d_hat|``, the attitude against the filtered command the inner loop
  tracks (``attitude_command_error_max_after_15s_rad``: against the raw outer-loop command);
- disturbance estimation errors: the true lumped disturbance is what the observer's model
  leaves unexplained over each sample interval, ``(x2(t_k+1) - x2(t_k)) / T - (f + G u)_k``,
  from the recorded true states (x2 = e_v outer, Theta_dot inner). Both it and the estimate
  carry sample-rate chattering, so they are compared as 50 ms running means (theory 9.3);
  ``*_rms`` is the RMS of the norm of the difference over t >= 5 s, ``*_max_10_12s`` its
  maximum over t in [10, 12] s;
- ``chattering_*``: mean absolute change of a, b and T_T between consecutive inner samples;
- ``inputs_within_limits``: every commanded input inside the airframe's limits and T_M > 0
  after the first second.

A run flown on sensors (``Recording.x_hat`` set; absent for the ``truth`` profile, whose
metrics stay exactly the above) adds ``estimation`` (:func:`estimation_metrics`): per follower
the RMS and max over t > 15 s of the estimation errors ``|p_hat - p|`` (m), ``|v_hat - v|``
(m/s) and the attitude error angle (rad, the angle of ``R_hat^T R``), the fleet's values (RMS
over followers and samples, max), the formation error computed from the estimates
(``formation_error_estimated_*``: what the controllers believe) beside the true one above, and
the largest innovation test ratio per group (``test_ratio_max``).
"""

from __future__ import annotations

import math

import numpy as np

from gcs_tools.sim.inprocess import Recording
from sitl.model import euler_rate_matrix

__all__ = ["attitude_error_angle", "compute_metrics", "estimation_metrics", "formation_errors", "settle_time"]


def formation_errors(rec: Recording, x: np.ndarray | None = None) -> np.ndarray:
    """``(K, N)`` distance of every follower from its slot, m (of the states ``x``: default the true ones)."""
    x = rec.x if x is None else x
    return np.linalg.norm(x[:, :, 0:3] - rec.delta - rec.leader[:, None, 0:3], axis=2)


def _quaternions(euler: np.ndarray) -> np.ndarray:
    """``(..., 4)`` unit quaternions (w, x, y, z) of Z-Y-X Euler angles ``(..., 3)`` rad."""
    c, s = np.cos(0.5 * euler), np.sin(0.5 * euler)
    cr, cp, cy = c[..., 0], c[..., 1], c[..., 2]
    sr, sp, sy = s[..., 0], s[..., 1], s[..., 2]
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=-1)


def attitude_error_angle(euler_hat: np.ndarray, euler: np.ndarray) -> np.ndarray:
    """Angle of the rotation between two attitudes given as Euler angles ``(..., 3)``, rad, in [0, pi]."""
    dot = np.abs(np.sum(_quaternions(euler_hat) * _quaternions(euler), axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def _rms_max(e: np.ndarray) -> tuple[list[float], list[float], float, float]:
    """Per-column RMS and max of ``e (K, N)``, and those over the whole array."""
    return (np.sqrt(np.mean(e ** 2, axis=0)).tolist(), e.max(axis=0).tolist(), float(np.sqrt(np.mean(e ** 2))),
            float(e.max()))


def estimation_metrics(rec: Recording, after_s: float = 15.0) -> dict | None:
    """The ``estimation`` table of a run on sensors (module docstring); None without estimates or samples."""
    late = rec.t > after_s
    if rec.x_hat is None or not late.any():
        return None
    x, xh = rec.x[late], rec.x_hat[late]
    out: dict = {"after_s": after_s, "profile": rec.info.get("sensors", {}).get("profile")}
    errors = {"position_m": np.linalg.norm(xh[:, :, 0:3] - x[:, :, 0:3], axis=2),
              "velocity_mps": np.linalg.norm(xh[:, :, 3:6] - x[:, :, 3:6], axis=2),
              "attitude_rad": attitude_error_angle(xh[:, :, 6:9], x[:, :, 6:9])}
    for name, e in errors.items():
        per_rms, per_max, rms, peak = _rms_max(e)
        out[f"{name}_rms"] = rms
        out[f"{name}_max"] = peak
        out[f"{name}_rms_per_vehicle"] = per_rms
        out[f"{name}_max_per_vehicle"] = per_max
    fe = formation_errors(rec, rec.x_hat)[late]
    out["formation_error_estimated_max_after_15s_m"] = float(fe.max())
    out["formation_error_estimated_rms_after_15s_m"] = float(np.sqrt(np.mean(fe ** 2)))
    ratios = rec.info.get("sensors", {}).get("test_ratio_max", {})
    out["test_ratio_max"] = {k: float(max(v)) for k, v in ratios.items()}
    out["innovations_rejected"] = {k: int(sum(v)) for k, v in rec.info.get("sensors", {}).get("rejected", {}).items()}
    return out


def settle_time(t: np.ndarray, e: np.ndarray, bound: float) -> float | None:
    """Time after which ``e`` stays below ``bound``; None if it ends above, 0 if never above."""
    above = np.flatnonzero(e >= bound)
    if above.size == 0:
        return 0.0
    last = above[-1]
    if last == e.size - 1:
        return None
    return float(t[last + 1])


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing running mean over ``window`` samples along axis 0 (first samples: shorter window)."""
    c = np.cumsum(x, axis=0)
    out = np.empty_like(c)
    out[:window] = c[:window] / np.arange(1, min(window, len(x)) + 1).reshape((-1,) + (1,) * (x.ndim - 1))
    out[window:] = (c[window:] - c[:-window]) / window
    return out


def outer_true_disturbance(rec: Recording) -> np.ndarray:
    """``(Ko, N, 3)`` true Delta_i over each outer sample interval.

    ``(e_v(t_k+1) - e_v(t_k)) / T - c_i (u_i + g e3)``: the disturbance averaged over the
    interval in which the control of sample k is held, from the recorded true states. The
    last sample repeats the one before it.
    """
    k = rec.outer_k
    v_rel = rec.x[:, :, 3:6] - rec.delta_dot
    e_v = np.einsum("ij,kjc->kic", rec.graph.H, v_rel[k]) - rec.graph.leader[None, :, None] * rec.leader[k, None, 3:6]
    out = np.empty_like(rec.outer_fgu)
    out[:-1] = np.diff(e_v, axis=0) / rec.outer_period_s - rec.outer_fgu[:-1]
    out[-1] = out[-2]
    return out


def inner_true_disturbance(rec: Recording) -> np.ndarray:
    """``(Ki, N, 3)`` true D_Theta over each inner sample interval.

    ``(Theta_dot(t_k+1) - Theta_dot(t_k)) / T - (f_Theta + G tau)_k`` with ``Theta_dot = W omega``
    from the recorded true states.
    """
    x = rec.x[rec.inner_k]
    rates = np.empty((*x.shape[:2], 3))
    W = np.zeros((3, 3))
    for a in range(x.shape[0]):
        for i in range(x.shape[1]):
            euler_rate_matrix(x[a, i, 6], x[a, i, 7], W)
            rates[a, i] = W @ x[a, i, 9:12]
    out = np.empty_like(rec.inner_fgu)
    out[:-1] = np.diff(rates, axis=0) / rec.inner_period_s - rec.inner_fgu[:-1]
    out[-1] = out[-2]
    return out


def _estimation(t: np.ndarray, d_hat: np.ndarray, d_true: np.ndarray, period_s: float) -> tuple[float, float]:
    window = max(1, round(0.05 / period_s))
    diff = np.linalg.norm(running_mean(d_hat, window) - running_mean(d_true, window), axis=2)
    late = t >= 5.0
    mid = (t >= 10.0) & (t <= 12.0)
    rms = float(np.sqrt(np.mean(diff[late] ** 2))) if late.any() else math.nan
    peak = float(diff[mid].max()) if mid.any() else math.nan
    return rms, peak


def _none_if_nan(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def compute_metrics(rec: Recording, observers: bool = True) -> dict:
    """The ``metrics`` table of ``report.json`` (see the module docstring for definitions).

    Parameters
    ----------
    rec : Recording
        A finished run.
    observers : bool
        False for controllers without observers (PID): the estimation metrics are null.
    """
    t = rec.t
    e = formation_errors(rec)
    e_max = e.max(axis=1)
    late = t > 15.0
    metrics: dict = {
        "formation_error_max_after_15s_m": float(e_max[late].max()) if late.any() else None,
        "formation_error_rms_after_15s_m": float(np.sqrt(np.mean(e[late] ** 2))) if late.any() else None,
        "formation_error_final_m": float(e_max[-1]),
        "time_to_0p1m_s": settle_time(t, e_max, 0.1),
        "time_to_0p02m_s": settle_time(t, e_max, 0.02),
    }
    ti = t[rec.inner_k]
    to = t[rec.outer_k]
    metrics["attitude_error_max_after_15s_rad"] = None
    metrics["attitude_command_error_max_after_15s_rad"] = None
    if rec.theta_ref is not None and (ti > 15.0).any():  # the controllers' commands were recorded
        att = np.abs(wrap_pi_array(rec.x[rec.inner_k, :, 6:9] - rec.theta_ref))
        att_cmd = np.abs(wrap_pi_array(rec.x[rec.outer_k, :, 6:9] - rec.theta_d))
        metrics["attitude_error_max_after_15s_rad"] = float(att[ti > 15.0].max())
        metrics["attitude_command_error_max_after_15s_rad"] = float(att_cmd[to > 15.0].max())
    if observers:
        o_rms, o_peak = _estimation(to, rec.outer_d_hat, outer_true_disturbance(rec), rec.outer_period_s)
        i_rms, i_peak = _estimation(ti, rec.inner_d_hat, inner_true_disturbance(rec), rec.inner_period_s)
    else:
        o_rms = o_peak = i_rms = i_peak = math.nan
    metrics["outer_disturbance_estimation_error_rms"] = _none_if_nan(o_rms)
    metrics["outer_disturbance_estimation_error_max_10_12s"] = _none_if_nan(o_peak)
    metrics["inner_disturbance_estimation_error_rms"] = _none_if_nan(i_rms)
    metrics["inner_disturbance_estimation_error_max_10_12s"] = _none_if_nan(i_peak)
    u_inner = rec.u[rec.inner_k]
    step = np.abs(np.diff(u_inner, axis=0)).mean(axis=(0, 1))
    metrics["chattering_a_rad"] = float(step[2])
    metrics["chattering_b_rad"] = float(step[3])
    metrics["chattering_T_T_N"] = float(step[1])
    ranges = {}
    inside = True
    for j, name in enumerate(("T_M_N", "T_T_N", "a_rad", "b_rad")):
        lo, hi = rec.limits[name]
        vmin, vmax = float(rec.u[:, :, j].min()), float(rec.u[:, :, j].max())
        ranges[name] = [vmin, vmax]
        inside &= lo - 1e-9 <= vmin and vmax <= hi + 1e-9
    after_1s = t > 1.0
    inside &= bool(np.all(rec.u[after_1s, :, 0] > 0.0)) if after_1s.any() else True
    metrics["inputs_within_limits"] = bool(inside)
    metrics["input_ranges"] = ranges
    if rec.x_hat is not None:
        metrics["estimation"] = estimation_metrics(rec)
    return metrics


def wrap_pi_array(x: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi), elementwise (the rule of ``fcs.control.levant.wrap_pi``)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def safety_metrics(rec: Recording, alt_max_m: float = 120.0, max_hor_dist_m: float = 1000.0) -> dict:
    """``min_separation_m`` and ``envelope_breaches`` from the world's true states.

    ``min_separation_m``: the least 3-D distance between two followers over the run (None for one
    follower); ``envelope_breaches``: the times a follower crossed the default ceiling or horizontal
    fence (:mod:`fcs.envelope`), counted per vehicle as entries into the outside. The floor is not
    counted here: the world does not know the modes, and takeoff and landing pass through it.
    """
    p = np.asarray(rec.x[:, :, 0:3], dtype=float)
    n = p.shape[1]
    separation = None
    if n > 1 and len(p):
        i, j = np.triu_indices(n, 1)
        separation = float(np.linalg.norm(p[:, i] - p[:, j], axis=2).min())
    alt = -p[:, :, 2]
    hor = np.hypot(p[:, :, 0], p[:, :, 1])
    outside = (alt > alt_max_m) | (hor > max_hor_dist_m)
    entries = int(np.sum(outside[1:] & ~outside[:-1]) + np.sum(outside[:1])) if len(p) else 0
    return {"min_separation_m": separation, "envelope_breaches": entries}

"""Run records: ``report.json``, time series and plots in one directory per run.

``DIR/report.json``   scenario, controller, mode, vehicles, durations, real-time factor, metrics
``DIR/timeseries.npz`` the recording at the outer-loop rate (see :func:`write_timeseries`)
``DIR/*.png``          the figures a reader of the paper expects (:mod:`gcs_tools.sim.plots`)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs_tools.sim.inprocess import Recording
from gcs_tools.sim.metrics import formation_errors, inner_true_disturbance, outer_true_disturbance, safety_metrics
from heliform import jit

__all__ = ["build_report", "write_timeseries"]


def build_report(
    scenario_name: str, controller: str, mode: str, rec: Recording, metrics: dict, extra: dict | None = None
) -> dict:
    """The ``report.json`` document of a run."""
    duration = float(rec.t[-1] + rec.info["plant_dt_s"]) if len(rec.t) else 0.0
    report = {
        "scenario": scenario_name,
        "controller": controller,
        "mode": mode,
        "vehicles": int(rec.x.shape[1]),
        "duration_s": duration,
        "wall_s": rec.wall_s,
        "real_time_factor": duration / rec.wall_s if rec.wall_s > 0 else None,
        "seed": rec.info.get("seed"),
        "rates_hz": rec.info.get("rates_hz"),
        "plant_dt_s": rec.info.get("plant_dt_s"),
        "kernel_backend": jit.backend(),
        "metrics": metrics,
        "safety": safety_metrics(rec),
    }
    if extra:
        report.update(extra)
    return report


def write_timeseries(path: Path, rec: Recording, observers: bool) -> None:
    """Save the recording, decimated to the outer-loop samples, as a compressed ``.npz``.

    Arrays: ``t`` (s), ``p_ned``, ``v_ned``, ``euler``, ``omega_b`` (K, N, 3), ``u`` (K, N, 4)
    [T_M, T_T, a, b], ``leader`` (K, 9), ``delta`` (K, N, 3), ``formation_error`` (K, N),
    ``theta_d`` (K, N, 3); at the inner samples ``t_inner``, ``theta_ref``; observers:
    ``outer_d_hat``/``outer_d_true`` (K, N, 3), ``inner_d_hat``/``inner_d_true`` (Ki, N, 3),
    ``outer_w_norm``, ``outer_rho``, ``inner_w_norm``, ``inner_rho`` (K, N). Arrays the recording
    does not have (a SITL run records no commands: ``theta_d``, ``theta_ref``) are left out.
    """
    k = rec.outer_k
    data = {
        "t": rec.t[k],
        "p_ned": rec.x[k, :, 0:3],
        "v_ned": rec.x[k, :, 3:6],
        "euler": rec.x[k, :, 6:9],
        "omega_b": rec.x[k, :, 9:12],
        "u": rec.u[k],
        "leader": rec.leader[k],
        "delta": rec.delta[k],
        "formation_error": formation_errors(rec)[k],
        "theta_d": rec.theta_d,
        "t_inner": rec.t[rec.inner_k],
        "theta_ref": rec.theta_ref,
    }
    if observers:
        data.update(
            outer_d_hat=rec.outer_d_hat,
            outer_d_true=outer_true_disturbance(rec),
            inner_d_hat=rec.inner_d_hat,
            inner_d_true=inner_true_disturbance(rec),
            outer_w_norm=rec.outer_w_norm,
            outer_rho=rec.outer_rho,
            inner_w_norm=rec.inner_w_norm,
            inner_rho=rec.inner_rho,
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **{k: v for k, v in data.items() if v is not None})

"""The configuration of the onboard estimator (:class:`fcs.control.estimator.Estimator`): noise, gates, spans.

:func:`fcs.control.sensing.estimator_config` derives one from a sensor profile. Plain data.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["EstimatorConfig"]


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise model, gates and initial uncertainty of the filter.

    Attributes
    ----------
    gyro_noise_density, accel_noise_density : float
        IMU white noise, rad/s/sqrt(Hz) and m/s^2/sqrt(Hz).
    gyro_bias_walk, accel_bias_walk, mag_bias_walk : float
        Bias random walks, rad/s/sqrt(s), m/s^2/sqrt(s) and gauss/sqrt(s).
    gnss_pos_sigma_min, gnss_vel_sigma_min : float
        Floors on the fix's reported accuracies (EKF2_GPS_P_NOISE, EKF2_GPS_V_NOISE), m and m/s.
    gnss_pos_gate, gnss_vel_gate, baro_gate, mag_gate : float
        Innovation gates, in standard deviations (EKF2_GPS_P_GATE, ..., default 5 / 5 / 5 / 3).
    baro_sigma : float
        Baro altitude noise, m.
    height_source : str
        ``"gnss"``: the fix's altitude is the height reference and the baro is fused only when no
        fix has been fused for ``baro_fallback_s``; ``"baro"``: the baro is, and fixes give
        horizontal position and velocity only (EKF2_HGT_REF).
    baro_fallback_s : float
        See ``height_source``, s.
    baro_offset_tau_s : float
        Time constant of the baro offset learnt from the GNSS height (``height_source = "gnss"``), s.
    mag_sigma : float
        Noise of each magnetometer axis, gauss (the unit of ``earth_field``).
    earth_field : (3,) float
        Earth magnetic field, NED, any unit (its declination is used).
    gravity : float
        m/s^2.
    buffer_s : float
        Span of the filter's history kept for delayed fixes, s (> the GNSS latency).
    filter_period_s : float
        Span of the filter's prediction, s (PX4 EKF2_PREDICT_US, 10 ms by default): the IMU samples are
        accumulated over it and the covariance is propagated once per span, and before every update; the
        output predictor integrates every sample. 0 predicts at every sample. In ``[0, buffer_s)``.
    gnss_reset_s : float
        A GNSS group (position, velocity) fusing nothing this long resets its states to the fix, s.
    imu_gap_s, gap_accel_sigma, gap_rate_sigma : float
        IMU samples further apart than ``imu_gap_s`` (s) are not integrated across: the filter coasts
        (:meth:`Estimator._coast`) with the unknown motion as 1-sigma acceleration (m/s^2) and rate (rad/s).
    accel_clip_mps2, clip_accel_sigma : float
        The accelerometer's full scale, m/s^2 (0: never clipped): a filter step over a sample at or beyond it
        on any axis adds a 1-sigma unknown acceleration ``clip_accel_sigma`` (m/s^2) to its velocity noise, as
        EKF2 does on a clipping IMU (BADACC_BIAS_PNOISE, 4.9 m/s^2), so the velocity the clip lost is taken
        from the next fixes instead of being explained by the attitude and biases.
    init_pos_sigma, init_vel_sigma, init_tilt_sigma, init_yaw_sigma, init_gyro_bias_sigma,
    init_accel_bias_sigma, init_mag_bias_sigma : float
        Initial 1-sigma uncertainties: m, m/s, rad, rad, rad/s, m/s^2, gauss.
    """

    gyro_noise_density: float = 3.0e-4
    accel_noise_density: float = 3.0e-3
    gyro_bias_walk: float = 4.0e-5
    accel_bias_walk: float = 3.0e-4
    mag_bias_walk: float = 0.0
    gnss_pos_sigma_min: float = 0.005
    gnss_vel_sigma_min: float = 0.02
    gnss_pos_gate: float = 5.0
    gnss_vel_gate: float = 5.0
    baro_sigma: float = 0.5
    baro_gate: float = 5.0
    height_source: str = "gnss"
    baro_fallback_s: float = 1.0
    baro_offset_tau_s: float = 5.0
    mag_sigma: float = 0.003
    mag_gate: float = 3.0
    earth_field: tuple[float, float, float] = (0.21523, 0.00771, 0.42741)  # as sitl.hil_link.MAG_NED_GAUSS
    gravity: float = 9.81
    buffer_s: float = 0.3
    filter_period_s: float = 0.01
    gnss_reset_s: float = 1.0
    imu_gap_s: float = 0.02
    gap_accel_sigma: float = 2.0
    gap_rate_sigma: float = 0.1
    accel_clip_mps2: float = 0.0
    clip_accel_sigma: float = 4.9
    init_pos_sigma: float = 0.5
    init_vel_sigma: float = 0.3
    init_tilt_sigma: float = 0.02
    init_yaw_sigma: float = 0.1
    init_gyro_bias_sigma: float = 0.01
    init_accel_bias_sigma: float = 0.1
    init_mag_bias_sigma: float = 0.005

    def __post_init__(self) -> None:
        if not 0.0 <= self.filter_period_s < self.buffer_s:
            raise ValueError(f"filter_period_s = {self.filter_period_s} s: must be in [0, buffer_s = {self.buffer_s})")
        if self.height_source not in ("gnss", "baro"):
            raise ValueError(f"height_source = {self.height_source!r}: 'gnss' or 'baro'")

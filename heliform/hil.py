"""The HIL link contract between the world (``sitl``) and a flight controller (``fcs``).

Both ends import this module, so the scaling of the actuator channels and the frames of the
state message are defined once.

World -> controller, every lockstep exchange (``time_usec`` = simulated time, microseconds):

- ``ODOMETRY`` (331): ``frame_id = child_frame_id = MAV_FRAME_LOCAL_NED``; x, y, z = p_ned (m);
  vx, vy, vz = v_ned (m/s); q = body -> NED attitude (w, x, y, z); rollspeed, pitchspeed,
  yawspeed = omega_b (rad/s, body FRD). All float32: the state the controller flies on.
- ``HIL_SENSOR`` (107), ``HIL_GPS`` (113), ``HIL_STATE_QUATERNION`` (115) at their configured
  rates, for sensor realism and PX4-compatible ground truth. Their position and velocity are
  integers (1e-7 deg, mm, cm/s), so the controller never feeds on them.

Controller -> world, one reply per exchange:

- ``HIL_ACTUATOR_CONTROLS`` (93) with the same ``time_usec``, ``mode`` (128 = armed),
  ``flags`` bit 0 (lockstep) and ``controls[0:4]`` = the inputs normalised by the airframe's
  limits (:func:`inputs_to_controls`):

  ===========  =========================  =======
  channel      input                      range
  ===========  =========================  =======
  controls[0]  T_M / T_M_max_N            [0, 1]
  controls[1]  T_T / max(|T_T_min|, T_T_max)  [-1, 1]
  controls[2]  a / a_max_rad              [-1, 1]
  controls[3]  b / b_max_rad              [-1, 1]
  ===========  =========================  =======
"""

from __future__ import annotations

import math

from heliform.airframe import Airframe

__all__ = ["MAV_FRAME_LOCAL_NED", "controls_to_inputs", "inputs_to_controls"]

MAV_FRAME_LOCAL_NED = 1
HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


def _scales(a: Airframe) -> tuple[float, float, float, float]:
    return a.T_M_max_N, max(abs(a.T_T_min_N), abs(a.T_T_max_N)), a.a_max_rad, a.b_max_rad


def inputs_to_controls(u: tuple[float, float, float, float] | list[float], a: Airframe) -> list[float]:
    """[T_M N, T_T N, a rad, b rad] -> the four normalised channels, clipped to their ranges."""
    scales = _scales(a)
    out = []
    for k, (value, scale) in enumerate(zip(u, scales, strict=True)):
        c = float(value) / scale
        lo = 0.0 if k == 0 else -1.0
        out.append(min(1.0, max(lo, c)) if math.isfinite(c) else 0.0)
    return out


def controls_to_inputs(controls, a: Airframe) -> list[float]:
    """The first four channels -> [T_M N, T_T N, a rad, b rad]; a non-finite channel becomes 0."""
    scales = _scales(a)
    return [float(c) * s if math.isfinite(c) else 0.0 for c, s in zip(controls[:4], scales, strict=True)]

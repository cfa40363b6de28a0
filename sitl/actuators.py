"""Actuators: from commanded to applied inputs, one plant step at a time.

Every plant step, for each vehicle and each input ``[T_M N, T_T N, a rad, b rad]``, in this order:

1. **NaN guard**: a NaN command is replaced by the previous (valid) command of that channel, so a
   NaN never reaches the plant (an infinite one is clipped by step 2).
2. **Saturation** to the airframe's limits ``[T_M_min, T_M_max]``, ``[T_T_min, T_T_max]``,
   ``|a| <= a_max``, ``|b| <= b_max``.
3. **Transport delay** ``servo_delay_s`` (rounded to whole steps, ``n = round(delay / dt)``): the
   plant gets the command of ``n`` steps ago (ring buffer; 0 = off).
4. **Slew-rate limit** (``T_M_slew_N_per_s``, ``T_T_slew_N_per_s``, ``flap_slew_rad_per_s`` for a
   and b; 0 = off): the output moves towards the delayed command by at most ``rate * dt``.
5. **Flapping lag** on a and b (``flap_tau_s``; 0 = off): first-order ``tau a_dot = a_s - a``,
   discretised exactly, ``a[k] = a[k-1] + (1 - exp(-dt / tau)) (a_s[k] - a[k-1])``. A unit step
   reaches ``1 - exp(-1) = 63.2 %`` after ``tau / dt`` steps.

Each stage keeps the value inside the limits (the slew and lag outputs are convex combinations of
values inside them). The applied input is then held over the plant step.
"""

from __future__ import annotations

import math

import numpy as np

from heliform.airframe import Airframe
from heliform.jit import kernel

__all__ = ["Actuators"]


@kernel
def _actuator_step(
    u_cmd: np.ndarray,
    last_cmd: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    ring: np.ndarray,
    head: np.ndarray,
    n_delay: np.ndarray,
    slew_step: np.ndarray,
    alpha: np.ndarray,
    slewed: np.ndarray,
    applied: np.ndarray,
) -> None:
    """One actuator step for N vehicles, in place on the state arrays (see the module docstring)."""
    for i in range(u_cmd.shape[0]):
        nd = n_delay[i]
        h = head[i]
        for j in range(4):
            c = u_cmd[i, j]
            if math.isnan(c):
                c = last_cmd[i, j]
            else:
                last_cmd[i, j] = c
            if c < lo[i, j]:
                c = lo[i, j]
            elif c > hi[i, j]:
                c = hi[i, j]
            if nd > 0:
                delayed = ring[i, h, j]
                ring[i, h, j] = c
            else:
                delayed = c
            s = slew_step[i, j]
            if s > 0.0:
                d = delayed - slewed[i, j]
                if d > s:
                    d = s
                elif d < -s:
                    d = -s
                slewed[i, j] = slewed[i, j] + d
            else:
                slewed[i, j] = delayed
            al = alpha[i, j]
            if al < 1.0:
                applied[i, j] = applied[i, j] + al * (slewed[i, j] - applied[i, j])
            else:
                applied[i, j] = slewed[i, j]
        if nd > 0:
            head[i] = (h + 1) % nd


class Actuators:
    """Saturation, delay, slew-rate limits and flapping lag of N vehicles.

    Parameters
    ----------
    airframes : list of Airframe
        One per vehicle; limits and actuator fields are read from them.
    dt : float
        Plant step, s.

    Attributes
    ----------
    applied : (N, 4) float
        Inputs applied during the last step, ``[T_M N, T_T N, a rad, b rad]`` (updated in place).
    n_delay : (N,) int
        Transport delay of each vehicle, steps.
    """

    def __init__(self, airframes: list[Airframe], dt: float) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt = {dt}: must be > 0")
        n = len(airframes)
        if n == 0:
            raise ValueError("at least one airframe is needed")
        self.dt = float(dt)
        self.lo = np.array([[a.T_M_min_N, a.T_T_min_N, -a.a_max_rad, -a.b_max_rad] for a in airframes])
        self.hi = np.array([[a.T_M_max_N, a.T_T_max_N, a.a_max_rad, a.b_max_rad] for a in airframes])
        self.slew_step = (
            np.array(
                [
                    [a.T_M_slew_N_per_s, a.T_T_slew_N_per_s, a.flap_slew_rad_per_s, a.flap_slew_rad_per_s]
                    for a in airframes
                ]
            )
            * self.dt
        )
        self.alpha = np.ones((n, 4))
        for i, a in enumerate(airframes):
            if a.flap_tau_s > 0.0:
                self.alpha[i, 2:] = -math.expm1(-self.dt / a.flap_tau_s)
        self.n_delay = np.array([round(a.servo_delay_s / self.dt) for a in airframes], dtype=np.int64)
        self._ring = np.zeros((n, max(1, int(self.n_delay.max())), 4))
        self._head = np.zeros(n, dtype=np.int64)
        self._last_cmd = np.zeros((n, 4))
        self._slewed = np.zeros((n, 4))
        self.applied = np.zeros((n, 4))

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles N."""
        return self.applied.shape[0]

    def reset(self, u0: np.ndarray) -> None:
        """Start from steady inputs ``u0`` (clipped to the limits): delay line, slew and lag states.

        Parameters
        ----------
        u0 : (N, 4) float
            Initial inputs ``[T_M N, T_T N, a rad, b rad]``; must be finite.
        """
        u0 = np.asarray(u0, dtype=float)
        if u0.shape != self.applied.shape:
            raise ValueError(f"u0 has shape {u0.shape}, expected {self.applied.shape}")
        if not np.all(np.isfinite(u0)):
            raise ValueError("u0 must be finite")
        u = np.clip(u0, self.lo, self.hi)
        self._last_cmd[:] = u
        self._ring[:] = u[:, None, :]
        self._head[:] = 0
        self._slewed[:] = u
        self.applied[:] = u

    def apply(self, u_cmd: np.ndarray) -> np.ndarray:
        """One step: turn commanded inputs into applied ones.

        Parameters
        ----------
        u_cmd : (N, 4) float
            Commanded ``[T_M N, T_T N, a rad, b rad]``; NaN entries repeat the previous command.

        Returns
        -------
        (N, 4) float
            The applied inputs: the :attr:`applied` array itself (overwritten next step).
        """
        if type(u_cmd) is not np.ndarray or u_cmd.dtype != np.float64:
            u_cmd = np.asarray(u_cmd, dtype=np.float64)
        if u_cmd.shape != self.applied.shape:
            raise ValueError(f"u_cmd has shape {u_cmd.shape}, expected {self.applied.shape}")
        _actuator_step(
            u_cmd,
            self._last_cmd,
            self.lo,
            self.hi,
            self._ring,
            self._head,
            self.n_delay,
            self.slew_step,
            self.alpha,
            self._slewed,
            self.applied,
        )
        return self.applied

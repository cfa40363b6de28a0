"""Controller parameters as plain, validated data: the gains, loop rates and limits of a follower's controller.

The records here are what the pure control code (``fcs.control``) is built from; they check
their own invariants on construction (theory 10 item 9). They are read from TOML by
:mod:`heliform.controller_config` (the reference ``heliform/data/controller.toml`` with a
scenario's or fleet file's overrides), which also names the field and its line on an error.

The gain records also give a packed ``vector()`` form for the numba kernels; the ``N_*``
(NFTSM) and ``G_*`` (observer) indices below are that layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "NEIGHBOUR_TICKS",
    "VARIANTS",
    "ControllerConfig",
    "NftsmGains",
    "ObserverGains",
    "PidGains",
    "Rates",
    "RbfNetwork",
    "Saturation",
]

#: Controller variants: the method, its two ablations and the cascaded PID baseline.
VARIANTS = ("fmnndo", "no-observer", "no-nn", "pid")
#: Which outer tick's neighbour states the formation law uses (docs/neighbours.md section 3).
NEIGHBOUR_TICKS = ("same", "previous")

# Packed NFTSM gains (NftsmGains.vector).
N_C1, N_C2, N_G1, N_G2, N_K1, N_K2, N_RHO, N_GAINS = range(8)
# Packed observer gains (ObserverGains.vector).
(G_K1, G_K2, G_K3, G_K4, G_GAMMA, G_SIGMA_W, G_GAMMA_RHO, G_SIGMA_RHO, G_MULTIVARIABLE,
 G_ADAPT_RATE, G_ADAPT_LEAK, G_ADAPT_BAND, G_ADAPT_MAX, G_GAINS) = range(14)


@dataclass(frozen=True)
class NftsmGains:
    """Surface and reaching-law gains (theory 6.2, 8).

    Raises
    ------
    ValueError
        Unless ``1 < gamma2 < 2``, ``gamma1 > gamma2``, ``0 < rho < 1`` and
        ``c1, c2, k1, k2 > 0`` (theory 10 item 9).
    """

    c1: float
    c2: float
    gamma1: float
    gamma2: float
    k1: float
    k2: float
    rho: float

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "k1", "k2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"NFTSM {name} = {value}: must be > 0 (theory 10 item 9)")
        if not 1.0 < self.gamma2 < 2.0:
            raise ValueError(f"NFTSM gamma2 = {self.gamma2}: must satisfy 1 < gamma2 < 2 (nonsingular)")
        if not self.gamma1 > self.gamma2:
            raise ValueError(f"NFTSM gamma1 = {self.gamma1}: must exceed gamma2 = {self.gamma2}")
        if not 0.0 < self.rho < 1.0:
            raise ValueError(f"NFTSM rho = {self.rho}: must satisfy 0 < rho < 1")

    def vector(self) -> np.ndarray:
        """Packed ``(N_GAINS,)`` form for the kernels."""
        return np.array([self.c1, self.c2, self.gamma1, self.gamma2, self.k1, self.k2, self.rho])



@dataclass(frozen=True)
class ObserverGains:
    """Gains of one FMNNDO (theory 5.5).

    Parameters
    ----------
    k1, k2 : float
        Finite-time (super-twisting) gains, > 0.
    k3, k4 : float
        Linear gains, >= 0.
    Gamma : float
        NN adaptation rate, >= 0 (0 switches the network off: the ``no-nn`` baseline).
    sigma_W : float
        Leakage of W_hat, >= 0.
    gamma_rho, sigma_rho : float
        Adaptation rate and leakage of rho_hat, >= 0.
    multivariable : bool
        Norm-based (True) or componentwise (False) finite-time terms.
    adapt_rate : float
        Growth rate of the adaptive gain scale ``ell`` while ``||e|| > adapt_band``, 1/s, >= 0;
        0 (the default) switches the adaptation off, ``ell = 1`` (theory 5.7).
    adapt_leak : float
        Rate at which ``ell`` leaks back towards 1 while ``||e|| <= adapt_band``, 1/s, >= 0.
    adapt_band : float
        Half-width mu of the sliding band on ``||e||``, in the units of x2 (m/s outer, rad/s
        inner), > 0.
    adapt_max : float
        Upper bound of ``ell``, >= 1: the switching gain never exceeds ``adapt_max k2``.
    """

    k1: float
    k2: float
    k3: float = 0.0
    k4: float = 0.0
    Gamma: float = 0.0
    sigma_W: float = 0.05
    gamma_rho: float = 1.0
    sigma_rho: float = 0.1
    multivariable: bool = True
    adapt_rate: float = 0.0
    adapt_leak: float = 0.0
    adapt_band: float = 0.01
    adapt_max: float = 1.0

    def __post_init__(self) -> None:
        for name in ("k1", "k2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"observer {name} = {value}: must be > 0 (theory 10 item 9)")
        for name in ("k3", "k4", "Gamma", "sigma_W", "gamma_rho", "sigma_rho", "adapt_rate", "adapt_leak"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"observer {name} = {value}: must be >= 0")
        if not (math.isfinite(self.adapt_max) and self.adapt_max >= 1.0):
            raise ValueError(f"observer adapt_max = {self.adapt_max}: must be >= 1 (theory 5.7)")
        if not (math.isfinite(self.adapt_band) and self.adapt_band > 0):
            raise ValueError(f"observer adapt_band = {self.adapt_band}: must be > 0 "
                             "(a zero band never lets the gain leak back, theory 5.7)")

    @property
    def adaptive(self) -> bool:
        """True when the switching gain adapts (theory 5.7)."""
        return self.adapt_rate > 0 and self.adapt_max > 1.0

    def vector(self) -> np.ndarray:
        """Packed ``(G_GAINS,)`` form for the kernels."""
        g = np.zeros(G_GAINS)
        g[G_K1], g[G_K2], g[G_K3], g[G_K4] = self.k1, self.k2, self.k3, self.k4
        g[G_GAMMA], g[G_SIGMA_W] = self.Gamma, self.sigma_W
        g[G_GAMMA_RHO], g[G_SIGMA_RHO] = self.gamma_rho, self.sigma_rho
        g[G_MULTIVARIABLE] = 1.0 if self.multivariable else 0.0
        g[G_ADAPT_RATE], g[G_ADAPT_LEAK] = self.adapt_rate, self.adapt_leak
        g[G_ADAPT_BAND], g[G_ADAPT_MAX] = self.adapt_band, self.adapt_max
        return g



@dataclass(frozen=True)
class RbfNetwork:
    """Layout of an RBF network (centres and width); the weights live in the observer.

    Parameters
    ----------
    nodes : int
        Number of basis functions N (>= 1).
    low, high : float
        Range of the equally spaced diagonal centres.
    width : float
        Common width b (> 0).
    input_dim : int
        Dimension d of the input (6: an error and its rate, 3 axes each).
    """

    nodes: int = 9
    low: float = -2.0
    high: float = 2.0
    width: float = 2.0
    input_dim: int = 6

    def __post_init__(self) -> None:
        if self.nodes < 1:
            raise ValueError(f"rbf nodes = {self.nodes}: must be >= 1")
        if not self.width > 0:
            raise ValueError(f"rbf width = {self.width}: must be > 0")
        if not self.high >= self.low:
            raise ValueError(f"rbf range [{self.low}, {self.high}] is empty")

    def centres(self) -> np.ndarray:
        """``(N, d)`` centres."""
        if self.nodes == 1:
            cbar = np.array([0.5 * (self.low + self.high)])
        else:
            cbar = np.linspace(self.low, self.high, self.nodes)
        return np.repeat(cbar[:, None], self.input_dim, axis=1).astype(float)

    def inv_two_b2(self) -> float:
        """``1 / (2 b^2)``."""
        return 1.0 / (2.0 * self.width * self.width)


@dataclass(frozen=True)
class Rates:
    """Loop rates, Hz. Each period must be a whole number of microseconds."""

    inner_hz: float = 500.0
    outer_hz: float = 200.0
    filter_hz: float = 1000.0

    def periods_us(self) -> tuple[int, int, int]:
        """(inner, outer, filter) periods in whole microseconds."""
        return tuple(round(1e6 / hz) for hz in (self.inner_hz, self.outer_hz, self.filter_hz))  # type: ignore[return-value]


@dataclass(frozen=True)
class Saturation:
    """Outer-loop limits (theory 3.2): specific force in units of g, tilt in rad."""

    xy_max_g: float = 0.5
    z_min_g: float = -2.0
    z_max_g: float = -0.3
    tilt_max_rad: float = 0.6


@dataclass(frozen=True)
class PidGains:
    """Cascaded PID baseline (theory 13.2)."""

    kp: float = 27.0
    ki: float = 27.0
    kd: float = 9.0
    integrator_limit_mps2: float = 3.0
    attitude_p: tuple[float, float, float] = (12.0, 12.0, 7.2)
    rate_p: tuple[float, float, float] = (60.0, 60.0, 36.0)
    rate_i_over_p: float = 2.5


@dataclass(frozen=True)
class ControllerConfig:
    """Everything a follower's controller needs besides the airframe and the graph.

    Attributes
    ----------
    filter_scale_max : float
        With an adaptive outer observer: the factor (>= 1) on the filter bound at full gain
        scale. The bound then follows the outer scale ``ell`` linearly, from ``filter_L`` at
        ``ell = 1`` to ``filter_scale_max filter_L`` at ``ell = adapt_max`` (theory 5.7); 1 keeps
        it static.
    variant : str
        ``fmnndo`` (the method), ``no-observer`` (estimates forced to 0), ``no-nn``
        (Gamma = 0 in both observers) or ``pid`` (the cascaded baseline).
    neighbour_tick : str
        ``same`` or ``previous``: which outer tick's neighbour and leader states the formation
        law uses (``NEIGHBOUR_TICKS``; docs/neighbours.md section 3).
    """

    rates: Rates
    outer_nftsm: NftsmGains
    outer_observer: ObserverGains
    outer_rbf: RbfNetwork
    saturation: Saturation
    inner_nftsm: NftsmGains
    inner_observer: ObserverGains
    inner_rbf: RbfNetwork
    filter_L: tuple[float, float, float]
    pid: PidGains
    variant: str = "fmnndo"
    neighbour_tick: str = "same"
    filter_scale_max: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.filter_scale_max) and self.filter_scale_max >= 1.0):
            raise ValueError(f"filter scale_max = {self.filter_scale_max}: must be >= 1 (theory 5.7)")

    @property
    def use_observer(self) -> bool:
        return self.variant in ("fmnndo", "no-nn")

    @property
    def filter_follows_gain(self) -> bool:
        """True when the filter bound follows the outer observer's adaptive gain scale (theory 5.7)."""
        return self.filter_scale_max > 1.0 and self.use_observer and self.outer_observer.adaptive

    def filter_L_array(self) -> np.ndarray:
        return np.array(self.filter_L, dtype=float)

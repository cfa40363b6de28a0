"""Coloured Gaussian noise from a linear shaping filter, sampled exactly at a fixed step.

A continuous filter ``x' = A x + B w``, ``y = C x`` driven by unit-intensity white noise ``w``
is discretised *exactly* (Van Loan's method): ``x[k+1] = Ad x[k] + e[k]`` with ``e[k] ~ N(0, Qd)``,
``Ad = expm(A dt)`` and ``Qd = int_0^dt expm(A s) B B^T expm(A^T s) ds``. The samples then have
the statistics of the continuous process at the sample instants, for any step. The output rows are
rescaled so that the *discrete* stationary variance ``diag(C P C^T)`` (``P = Ad P Ad^T + Qd``)
equals the requested one to round-off, and the state starts from the stationary distribution, so
the process is stationary from its first sample.

Each vehicle draws from its own generator (spawned from one seed), so vehicle i sees the same
noise whatever the fleet size. Normal deviates are drawn in blocks to keep the per-step cost low.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from heliform.jit import kernel

__all__ = ["ShapingFilter", "discretize_noise"]

_BLOCK = 1024


def discretize_noise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of ``x' = A x + B w`` with white ``w`` of unit intensity.

    Parameters
    ----------
    A : (S, S) float
        Continuous state matrix, 1/s.
    B : (S, M) float
        Noise input matrix.
    dt : float
        Sample step, s.

    Returns
    -------
    Ad : (S, S) float
        ``expm(A dt)``.
    Qd : (S, S) float
        Covariance of the discrete process noise.
    """
    S = A.shape[0]
    M = np.zeros((2 * S, 2 * S))
    M[:S, :S] = -A
    M[:S, S:] = B @ B.T
    M[S:, S:] = A.T
    F = scipy.linalg.expm(M * dt)
    Ad = F[S:, S:].T
    Qd = Ad @ F[:S, S:]
    Qd = 0.5 * (Qd + Qd.T)
    return Ad, Qd


def _sqrt_psd(Q: np.ndarray) -> np.ndarray:
    """A matrix L with ``L L^T = Q`` for a symmetric positive semi-definite Q."""
    try:
        return np.linalg.cholesky(Q)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(Q)
        return V * np.sqrt(np.clip(w, 0.0, None))


@kernel
def _advance(x: np.ndarray, Ad: np.ndarray, Ld: np.ndarray, noise: np.ndarray, tmp: np.ndarray) -> None:
    """``x[i] <- Ad x[i] + Ld noise[i]`` for every row i; x, noise (N, S)."""
    S = x.shape[1]
    for i in range(x.shape[0]):
        for r in range(S):
            acc = 0.0
            for c in range(S):
                acc += Ad[r, c] * x[i, c] + Ld[r, c] * noise[i, c]
            tmp[r] = acc
        for r in range(S):
            x[i, r] = tmp[r]


@kernel
def _output_add(x: np.ndarray, C: np.ndarray, out: np.ndarray) -> None:
    """``out[i] += C x[i]`` for every row i; x (N, S), C (P, S), out (N, P)."""
    for i in range(x.shape[0]):
        for r in range(C.shape[0]):
            acc = 0.0
            for c in range(C.shape[1]):
                acc += C[r, c] * x[i, c]
            out[i, r] += acc


class ShapingFilter:
    """N independent copies of one shaping filter, advanced one fixed step at a time.

    Parameters
    ----------
    A : (S, S) float
        Continuous state matrix, 1/s.
    B : (S, M) float
        Noise input matrix (unit-intensity white noise, M channels).
    C : (P, S) float
        Output matrix; its rows are rescaled when ``output_std`` is given.
    dt : float
        Sample step, s.
    n_vehicles : int
        Number of independent copies N.
    seed : int or numpy.random.SeedSequence
        Root of the per-vehicle streams.
    output_std : (P,) float, optional
        Stationary standard deviation wanted for each output (exact, discrete).
    rotate : (P, P) float, optional
        Applied to the outputs after the rescaling (e.g. turbulence axes -> NED).

    Attributes
    ----------
    Ad, Qd, C : ndarray
        Discrete model; ``C`` after rescaling and rotation.
    P : (S, S) float
        Discrete stationary state covariance.
    x : (N, S) float
        Current states.
    k : int
        Number of steps taken.
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        dt: float,
        n_vehicles: int,
        seed: int | np.random.SeedSequence,
        output_std: np.ndarray | None = None,
        rotate: np.ndarray | None = None,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt = {dt}: must be > 0")
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float)
        C = np.array(C, dtype=float)
        self.dt = float(dt)
        Ad, self.Qd = discretize_noise(A, B, self.dt)
        self.Ad = np.ascontiguousarray(Ad)
        self.P = scipy.linalg.solve_discrete_lyapunov(self.Ad, self.Qd)
        self.P = 0.5 * (self.P + self.P.T)
        if output_std is not None:
            var = np.einsum("ps,st,pt->p", C, self.P, C)
            C = C * (np.asarray(output_std, dtype=float) / np.sqrt(var))[:, None]
        if rotate is not None:
            C = np.asarray(rotate, dtype=float) @ C
        self.C = np.ascontiguousarray(C)
        self.Ld = _sqrt_psd(self.Qd)
        S = A.shape[0]
        self.n_vehicles = int(n_vehicles)
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self._rngs = [np.random.default_rng(child) for child in seq.spawn(self.n_vehicles)]
        L0 = _sqrt_psd(self.P)
        self.x = np.empty((self.n_vehicles, S))
        for i, rng in enumerate(self._rngs):
            self.x[i] = L0 @ rng.standard_normal(S)
        self._noise = np.empty((_BLOCK, self.n_vehicles, S))
        self._next = _BLOCK
        self._tmp = np.empty(S)
        self.k = 0

    def output_variance(self) -> np.ndarray:
        """``(P,)`` exact stationary variance of each output of the discrete process."""
        return np.einsum("ps,st,pt->p", self.C, self.P, self.C)

    def _refill(self) -> None:
        S = self._noise.shape[2]
        for i, rng in enumerate(self._rngs):
            self._noise[:, i, :] = rng.standard_normal((_BLOCK, S))
        self._next = 0

    def advance_to(self, k: int) -> None:
        """Take steps until ``self.k == k``.

        Raises
        ------
        ValueError
            If ``k`` is behind the current step (a stochastic process cannot go back).
        """
        if k < self.k:
            raise ValueError(f"shaping filter is at step {self.k}; cannot go back to step {k}")
        while self.k < k:
            if self._next == _BLOCK:
                self._refill()
            _advance(self.x, self.Ad, self.Ld, self._noise[self._next], self._tmp)
            self._next += 1
            self.k += 1

    def add_output(self, out: np.ndarray) -> None:
        """``out += C x`` for every vehicle; ``out : (N, P)``."""
        _output_add(self.x, self.C, out)

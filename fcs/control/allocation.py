"""The affine torque map and its inverse (theory 3.3).

With small flapping angles and T_M fixed by the outer loop, the body torque is affine in
``u_a = [a, b, T_T]``:

.. code-block:: text

    tau ~= A(T_M) u_a + B(T_M),    K = h_M T_M + k_beta
    A = [[-Q_M, K, -h_T], [K, Q_M, 0], [y_M T_M, l_M T_M, l_T]]
    B = [-y_M T_M, l_M T_M + Q_T(T_T_prev), -Q_M]

and ``u_a = A^-1 (tau_c - B)``, then saturated. Q_T uses the previous sample's tail thrust
(the map would otherwise be implicit in T_T). Parameters are a nominal airframe vector
(``heliform.airframe.Airframe.vector``).
"""

from __future__ import annotations

import math

from heliform.airframe import (
    P_A_MAX,
    P_B_MAX,
    P_CQM,
    P_CQT,
    P_DQM,
    P_DQT,
    P_HM,
    P_HT,
    P_KBETA,
    P_LM,
    P_LT,
    P_TT_MAX,
    P_TT_MIN,
    P_YM,
)
from heliform.jit import kernel

__all__ = ["allocate", "torque_map"]


@kernel
def torque_map(T_M: float, T_T_prev: float, prm, A, B) -> None:
    """Fill ``A (3, 3)`` and ``B (3,)`` of the affine torque map at thrust ``T_M`` (N)."""
    Q_M = prm[P_CQM] * max(T_M, 0.0) ** 1.5 + prm[P_DQM]
    Q_T = prm[P_CQT] * math.copysign(abs(T_T_prev) ** 1.5, T_T_prev) + prm[P_DQT]
    K = prm[P_HM] * T_M + prm[P_KBETA]
    A[0, 0], A[0, 1], A[0, 2] = -Q_M, K, -prm[P_HT]
    A[1, 0], A[1, 1], A[1, 2] = K, Q_M, 0.0
    A[2, 0], A[2, 1], A[2, 2] = prm[P_YM] * T_M, prm[P_LM] * T_M, prm[P_LT]
    B[0] = -prm[P_YM] * T_M
    B[1] = prm[P_LM] * T_M + Q_T
    B[2] = -Q_M


@kernel
def allocate(tau_c, T_M: float, T_T_prev: float, prm, A, B, out, tau_realised) -> None:
    """Flapping angles and tail thrust for a commanded torque, saturated.

    Parameters
    ----------
    tau_c : (3,) float
        Commanded body torque, N m, FRD.
    T_M : float
        Main-rotor thrust of this sample, N.
    T_T_prev : float
        Tail thrust of the previous sample, N (for Q_T).
    prm : (N_PARAMS,) float
        Nominal airframe vector.
    A, B : (3, 3), (3,) float
        Work arrays; receive the torque map.
    out : (3,) float
        Receives [a (rad), b (rad), T_T (N)] after saturation.
    tau_realised : (3,) float
        Receives ``A out + B``: the torque the saturated command realises in the nominal
        model (the input the inner observer is told about).
    """
    torque_map(T_M, T_T_prev, prm, A, B)
    r0 = tau_c[0] - B[0]
    r1 = tau_c[1] - B[1]
    r2 = tau_c[2] - B[2]
    # Cramer's rule on the 3x3 system A x = r.
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    x0 = (r0 * c00 + A[0, 1] * (A[1, 2] * r2 - r1 * A[2, 2]) + A[0, 2] * (r1 * A[2, 1] - A[1, 1] * r2)) / det
    x1 = (A[0, 0] * (r1 * A[2, 2] - A[1, 2] * r2) + r0 * c01 + A[0, 2] * (A[1, 0] * r2 - r1 * A[2, 0])) / det
    x2 = (A[0, 0] * (A[1, 1] * r2 - r1 * A[2, 1]) + A[0, 1] * (r1 * A[2, 0] - A[1, 0] * r2) + r0 * c02) / det
    a_max, b_max = prm[P_A_MAX], prm[P_B_MAX]
    out[0] = min(a_max, max(-a_max, x0))
    out[1] = min(b_max, max(-b_max, x1))
    out[2] = min(prm[P_TT_MAX], max(prm[P_TT_MIN], x2))
    for k in range(3):
        tau_realised[k] = A[k, 0] * out[0] + A[k, 1] * out[1] + A[k, 2] * out[2] + B[k]

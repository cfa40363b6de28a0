"""Airframes: the physical parameters of a helicopter, as data.

An airframe is a TOML file (``heliform/airframes/NAME.toml`` or any path) validated on load
into an :class:`Airframe`. The plant (``sitl``) integrates the true airframe; the flight
controller (``fcs``) uses a nominal one for its model-based terms. A scenario's model
uncertainty is the difference between the two (:meth:`Airframe.perturbed`).

Numerical kernels take the airframe as a flat float64 vector (:meth:`Airframe.vector`),
indexed by the ``P_*`` constants of this module.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from heliform.config import ConfigError, Table, shipped_names

__all__ = [
    "Airframe",
    "available_airframes",
    "load_airframe",
    "parse_airframe",
]

# Indices into Airframe.vector(); kernels read parameters by these names.
P_MASS, P_JX, P_JY, P_JZ = 0, 1, 2, 3
P_HM, P_LM, P_YM, P_HT, P_LT = 4, 5, 6, 7, 8
P_CQM, P_DQM, P_CQT, P_DQT, P_KBETA = 9, 10, 11, 12, 13
P_G, P_DRAG = 14, 15
P_TM_MIN, P_TM_MAX, P_TT_MIN, P_TT_MAX, P_A_MAX, P_B_MAX = 16, 17, 18, 19, 20, 21
N_PARAMS = 22


@dataclass(frozen=True)
class Airframe:
    """Parameters of one small-scale helicopter (theory section 2.5).

    Attributes
    ----------
    name : str
        Identifier (file stem).
    mass_kg : float
        Mass m, kg.
    Jx_kgm2, Jy_kgm2, Jz_kgm2 : float
        Principal moments of inertia about the body axes (FRD), kg m^2.
    h_M_m, l_M_m, y_M_m : float
        Main-rotor hub above, forward of and right of the CG, m.
    h_T_m, l_T_m : float
        Tail-rotor hub above and aft of the CG, m.
    CQ_M, DQ_M : float
        Main-rotor reaction torque ``Q_M = CQ_M T_M^1.5 + DQ_M``; N m / N^1.5 and N m.
    CQ_T, DQ_T : float
        Tail-rotor reaction torque ``Q_T = CQ_T |T_T|^1.5 sign(T_T) + DQ_T``.
    k_beta_Nm_per_rad : float
        Hub / flapping spring stiffness k_beta, N m / rad.
    g_mps2 : float
        Gravity, m/s^2 (acts along +z NED).
    T_M_min_N, T_M_max_N, T_T_min_N, T_T_max_N : float
        Thrust limits, N.
    a_max_rad, b_max_rad : float
        Longitudinal and lateral flapping limits (symmetric), rad.
    T_M_slew_N_per_s, T_T_slew_N_per_s, flap_slew_rad_per_s : float
        Actuator slew-rate limits; 0 disables.
    flap_tau_s : float
        First-order flapping (tip-path-plane) lag time constant, s; 0 disables.
    servo_delay_s : float
        Transport delay of all commands, s; 0 disables.
    drag_kg_per_m : float
        Quadratic drag coefficient k: force ``-k (v - w) |v - w|`` on the air-relative
        velocity, kg/m; 0 disables.
    """

    name: str
    mass_kg: float
    Jx_kgm2: float
    Jy_kgm2: float
    Jz_kgm2: float
    h_M_m: float
    l_M_m: float
    y_M_m: float
    h_T_m: float
    l_T_m: float
    CQ_M: float
    DQ_M: float
    CQ_T: float
    DQ_T: float
    k_beta_Nm_per_rad: float
    g_mps2: float = 9.81
    T_M_min_N: float = 0.0
    T_M_max_N: float = 120.0
    T_T_min_N: float = -15.0
    T_T_max_N: float = 15.0
    a_max_rad: float = 0.35
    b_max_rad: float = 0.35
    T_M_slew_N_per_s: float = 0.0
    T_T_slew_N_per_s: float = 0.0
    flap_slew_rad_per_s: float = 0.0
    flap_tau_s: float = 0.0
    servo_delay_s: float = 0.0
    drag_kg_per_m: float = 0.0

    def vector(self) -> np.ndarray:
        """The parameters as a ``(N_PARAMS,)`` float64 vector, indexed by the ``P_*`` constants."""
        p = np.zeros(N_PARAMS)
        p[P_MASS], p[P_JX], p[P_JY], p[P_JZ] = self.mass_kg, self.Jx_kgm2, self.Jy_kgm2, self.Jz_kgm2
        p[P_HM], p[P_LM], p[P_YM], p[P_HT], p[P_LT] = self.h_M_m, self.l_M_m, self.y_M_m, self.h_T_m, self.l_T_m
        p[P_CQM], p[P_DQM], p[P_CQT], p[P_DQT] = self.CQ_M, self.DQ_M, self.CQ_T, self.DQ_T
        p[P_KBETA], p[P_G], p[P_DRAG] = self.k_beta_Nm_per_rad, self.g_mps2, self.drag_kg_per_m
        p[P_TM_MIN], p[P_TM_MAX] = self.T_M_min_N, self.T_M_max_N
        p[P_TT_MIN], p[P_TT_MAX] = self.T_T_min_N, self.T_T_max_N
        p[P_A_MAX], p[P_B_MAX] = self.a_max_rad, self.b_max_rad
        return p

    def inertia(self) -> np.ndarray:
        """``(3,)`` principal inertias [Jx, Jy, Jz], kg m^2."""
        return np.array([self.Jx_kgm2, self.Jy_kgm2, self.Jz_kgm2])

    def perturbed(
        self,
        mass: float = 0.0,
        inertia: float = 0.0,
        h_M: float = 0.0,
        k_beta: float = 0.0,
        CQ_M: float = 0.0,
        drag_kg_per_m: float | None = None,
    ) -> Airframe:
        """A "true plant" that differs from this nominal one by relative errors.

        Parameters
        ----------
        mass, inertia, h_M, k_beta, CQ_M : float
            Relative changes (0.1 = +10 %) of m, all of J, h_M, k_beta and CQ_M.
        drag_kg_per_m : float, optional
            Absolute drag coefficient of the true plant (the nominal model may have none).

        Returns
        -------
        Airframe
            A new airframe named ``"<name>+uncertain"``.
        """
        changes = {
            "name": f"{self.name}+uncertain",
            "mass_kg": self.mass_kg * (1.0 + mass),
            "Jx_kgm2": self.Jx_kgm2 * (1.0 + inertia),
            "Jy_kgm2": self.Jy_kgm2 * (1.0 + inertia),
            "Jz_kgm2": self.Jz_kgm2 * (1.0 + inertia),
            "h_M_m": self.h_M_m * (1.0 + h_M),
            "k_beta_Nm_per_rad": self.k_beta_Nm_per_rad * (1.0 + k_beta),
            "CQ_M": self.CQ_M * (1.0 + CQ_M),
        }
        if drag_kg_per_m is not None:
            changes["drag_kg_per_m"] = drag_kg_per_m
        result = dataclasses.replace(self, **changes)
        _check_physical(result, source="<perturbed>")
        return result


# (table, key, attribute, bound): bound "pos" = > 0, "nonneg" = >= 0, None = any finite.
_FIELDS: tuple[tuple[str, str, str, str | None], ...] = (
    ("mass", "mass_kg", "mass_kg", "pos"),
    ("mass", "Jx_kgm2", "Jx_kgm2", "pos"),
    ("mass", "Jy_kgm2", "Jy_kgm2", "pos"),
    ("mass", "Jz_kgm2", "Jz_kgm2", "pos"),
    ("rotor", "h_M_m", "h_M_m", "pos"),
    ("rotor", "l_M_m", "l_M_m", None),
    ("rotor", "y_M_m", "y_M_m", None),
    ("rotor", "h_T_m", "h_T_m", None),
    ("rotor", "l_T_m", "l_T_m", "pos"),
    ("rotor", "CQ_M", "CQ_M", "pos"),
    ("rotor", "DQ_M", "DQ_M", "nonneg"),
    ("rotor", "CQ_T", "CQ_T", "nonneg"),
    ("rotor", "DQ_T", "DQ_T", "nonneg"),
    ("rotor", "k_beta_Nm_per_rad", "k_beta_Nm_per_rad", "nonneg"),
    ("environment", "g_mps2", "g_mps2", "pos"),
    ("limits", "T_M_min_N", "T_M_min_N", "nonneg"),
    ("limits", "T_M_max_N", "T_M_max_N", "pos"),
    ("limits", "T_T_min_N", "T_T_min_N", None),
    ("limits", "T_T_max_N", "T_T_max_N", None),
    ("limits", "a_max_rad", "a_max_rad", "pos"),
    ("limits", "b_max_rad", "b_max_rad", "pos"),
    ("actuators", "T_M_slew_N_per_s", "T_M_slew_N_per_s", "nonneg"),
    ("actuators", "T_T_slew_N_per_s", "T_T_slew_N_per_s", "nonneg"),
    ("actuators", "flap_slew_rad_per_s", "flap_slew_rad_per_s", "nonneg"),
    ("actuators", "flap_tau_s", "flap_tau_s", "nonneg"),
    ("actuators", "servo_delay_s", "servo_delay_s", "nonneg"),
    ("aero", "drag_kg_per_m", "drag_kg_per_m", "nonneg"),
)
_REQUIRED_TABLES = ("mass", "rotor")
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Airframe)}


def parse_airframe(root: Table) -> Airframe:
    """Validate a parsed airframe file.

    Parameters
    ----------
    root : Table
        The whole file.

    Returns
    -------
    Airframe

    Raises
    ------
    ConfigError
        A missing, misspelt or non-physical field, named with its line.
    """
    root.reject_unknown({"airframe", "mass", "rotor", "environment", "limits", "actuators", "aero"})
    head = root.table("airframe", required=False)
    head.reject_unknown({"name", "description"})
    name = head.string("name", default=Path(root.source).stem)
    values: dict[str, float] = {}
    by_table: dict[str, list[str]] = {}
    for table, key, _, _ in _FIELDS:
        by_table.setdefault(table, []).append(key)
    for table_name, keys in by_table.items():
        table = root.table(table_name, required=table_name in _REQUIRED_TABLES)
        table.reject_unknown(set(keys))
    for table_name, key, attr, bound in _FIELDS:
        table = root.table(table_name, required=table_name in _REQUIRED_TABLES)
        default = _DEFAULTS[attr]
        default = None if default is dataclasses.MISSING else default
        if bound == "pos":
            values[attr] = table.number(key, default, gt=0.0)
        elif bound == "nonneg":
            values[attr] = table.number(key, default, ge=0.0)
        else:
            values[attr] = table.number(key, default)
    airframe = Airframe(name=name, **values)
    _check_physical(airframe, root.source, root)
    return airframe


def _check_physical(a: Airframe, source: str, root: Table | None = None) -> None:
    """Cross-field checks: limits ordered, inertias satisfy the triangle inequality."""

    def fail(table: str, key: str, message: str) -> None:
        if root is not None:
            raise root.table(table, required=False).error(key, message)
        raise ConfigError(source, None, f"{table}.{key}", message)

    if a.T_M_max_N <= a.T_M_min_N:
        fail("limits", "T_M_max_N", f"= {a.T_M_max_N}: must exceed T_M_min_N = {a.T_M_min_N}")
    if a.T_T_max_N <= a.T_T_min_N:
        fail("limits", "T_T_max_N", f"= {a.T_T_max_N}: must exceed T_T_min_N = {a.T_T_min_N}")
    if a.T_M_max_N <= a.mass_kg * a.g_mps2:
        weight = a.mass_kg * a.g_mps2
        fail("limits", "T_M_max_N", f"= {a.T_M_max_N} N cannot lift {a.mass_kg} kg (needs > {weight:.2f} N)")
    J = (a.Jx_kgm2, a.Jy_kgm2, a.Jz_kgm2)
    names = ("Jx_kgm2", "Jy_kgm2", "Jz_kgm2")
    for i in range(3):
        if J[i] > J[(i + 1) % 3] + J[(i + 2) % 3]:
            fail("mass", names[i], f"= {J[i]}: violates the triangle inequality of principal inertias")


def available_airframes() -> list[str]:
    """Names of the airframes shipped with the package."""
    return shipped_names("airframes")


def load_airframe(name_or_path: str | Path = "xcell60") -> Airframe:
    """Load an airframe by shipped name (``"xcell60"``) or by file path.

    Raises
    ------
    ConfigError
        Unknown name, unreadable file, or invalid content (field and line named).
    """
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.is_file():  # a folder of that name is not the file
        return parse_airframe(Table.from_file(candidate))
    folder = resources.files("heliform") / "airframes"
    resource = folder / f"{name_or_path}.toml"
    if not resource.is_file():
        raise ConfigError(
            str(name_or_path), None, "", f"unknown airframe (shipped: {', '.join(available_airframes())})"
        )
    text = resource.read_text(encoding="utf-8")
    return parse_airframe(Table.from_text(text, source=f"airframes/{name_or_path}.toml"))

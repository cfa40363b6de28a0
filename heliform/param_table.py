"""The vehicle's parameter table as data: every parameter's MAVLink id, field, range and default.

MAVLink exposes parameters as 16-character ids with float values; the set never changes
at run time (conventions.md section 3). Each parameter maps to one field of the controller
table (``heliform/data/controller.toml`` layout) or of the service settings, with a
documented range. The vehicle's store of current values is ``fcs.params.ParamStore``; the
ground tools read the defaults from here (:func:`default_values`) without the flight code.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from heliform.controller import VARIANTS
from heliform.controller_config import controller_tree

__all__ = [
    "BY_NAME", "LEADER_DEFAULTS", "LEADER_PARAMS", "PARAMS", "SERVICE_DEFAULTS", "ParamSpec", "default_tree",
    "default_values", "get_path", "set_path",
]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Attributes
    ----------
    name : str
        MAVLink id (<= 16 characters).
    path : tuple of str
        ``("controller", table..., key)`` or ``("service", key)``; for vectors the last
        element is ``key[index]``.
    low, high : float
        Inclusive range.
    description : str
        Meaning and unit.
    integer : bool
        Integer-valued (still sent as a float).
    """

    name: str
    path: tuple[str, ...]
    low: float
    high: float
    description: str
    integer: bool = False

    @property
    def controller(self) -> bool:
        return self.path[0] == "controller"


def _nftsm(prefix: str, table: str) -> list[ParamSpec]:
    return [
        ParamSpec(f"{prefix}_C1", ("controller", table, "nftsm", "c1"), 1e-3, 100.0, "surface weight c1"),
        ParamSpec(f"{prefix}_C2", ("controller", table, "nftsm", "c2"), 1e-3, 100.0, "surface weight c2"),
        ParamSpec(f"{prefix}_G1", ("controller", table, "nftsm", "gamma1"), 1.0, 5.0, "exponent gamma1 (> gamma2)"),
        ParamSpec(f"{prefix}_G2", ("controller", table, "nftsm", "gamma2"), 1.01, 1.99, "exponent gamma2 in (1, 2)"),
        ParamSpec(f"{prefix}_K1", ("controller", table, "nftsm", "k1"), 1e-3, 500.0, "linear reaching gain k1"),
        ParamSpec(f"{prefix}_K2", ("controller", table, "nftsm", "k2"), 1e-3, 500.0, "power reaching gain k2"),
        ParamSpec(f"{prefix}_RHO", ("controller", table, "nftsm", "rho"), 0.01, 0.99, "reaching exponent rho"),
    ]


def _observer(prefix: str, table: str) -> list[ParamSpec]:
    obs = ("controller", table, "observer")
    return [
        ParamSpec(f"{prefix}_K1", (*obs, "k1"), 1e-3, 1000.0, "super-twisting gain k1"),
        ParamSpec(f"{prefix}_K2", (*obs, "k2"), 1e-3, 1000.0, "super-twisting gain k2"),
        ParamSpec(f"{prefix}_K3", (*obs, "k3"), 0.0, 1000.0, "linear gain k3"),
        ParamSpec(f"{prefix}_K4", (*obs, "k4"), 0.0, 1000.0, "linear gain k4"),
        ParamSpec(f"{prefix}_GAMMA", (*obs, "Gamma"), 0.0, 100.0, "NN adaptation rate Gamma (0: network off)"),
        ParamSpec(f"{prefix}_SIGW", (*obs, "sigma_W"), 0.0, 10.0, "NN weight leakage sigma_W"),
        ParamSpec(f"{prefix}_GRHO", (*obs, "gamma_rho"), 0.0, 100.0, "bound adaptation rate gamma_rho"),
        ParamSpec(f"{prefix}_SRHO", (*obs, "sigma_rho"), 0.0, 10.0, "bound leakage sigma_rho"),
    ]


#: Every parameter, in the order PARAM_REQUEST_LIST reports them.
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("CTRL_VARIANT", ("service", "variant"), 0, len(VARIANTS) - 1,
              "controller: 0 fmnndo, 1 no-observer, 2 no-nn, 3 pid", integer=True),
    # Loop rates are read-only here: they are fleet-wide (heliform.schedule), set in the scenario file.
    ParamSpec("RATE_INNER_HZ", ("controller", "rates", "inner_hz"), 50.0, 1000.0, "inner loop rate, Hz"),
    ParamSpec("RATE_OUTER_HZ", ("controller", "rates", "outer_hz"), 10.0, 1000.0, "outer loop rate, Hz"),
    ParamSpec("RATE_FILTER_HZ", ("controller", "rates", "filter_hz"), 50.0, 1000.0, "command filter rate, Hz"),
    *_nftsm("ON", "outer"),
    *_observer("OO", "outer"),
    *_nftsm("IN", "inner"),
    *_observer("IO", "inner"),
    ParamSpec("FLT_L_ROLL", ("controller", "filter", "L[0]"), 0.1, 5000.0, "filter bound L, roll, rad/s^3"),
    ParamSpec("FLT_L_PITCH", ("controller", "filter", "L[1]"), 0.1, 5000.0, "filter bound L, pitch, rad/s^3"),
    ParamSpec("FLT_L_YAW", ("controller", "filter", "L[2]"), 0.1, 5000.0, "filter bound L, yaw, rad/s^3"),
    ParamSpec("SAT_XY_G", ("controller", "outer", "saturation", "xy_max_g"), 0.05, 1.0, "|u_x|, |u_y| limit, g"),
    ParamSpec("SAT_TILT_RAD", ("controller", "outer", "saturation", "tilt_max_rad"), 0.05, 1.2, "tilt limit, rad"),
    ParamSpec("TKO_ALT_M", ("service", "takeoff_alt_m"), 0.5, 100.0, "default takeoff altitude, m"),
    ParamSpec("TKO_SPEED", ("service", "takeoff_speed_mps"), 0.1, 5.0, "takeoff climb rate, m/s"),
    ParamSpec("LND_SPEED", ("service", "land_speed_mps"), 0.1, 3.0, "landing descent rate, m/s"),
    ParamSpec("RTL_RETURN_ALT", ("service", "rtl_return_alt_m"), 0.5, 500.0,
              "RTL: lowest return altitude (higher if already higher; at most GF_ALT_MAX), m above ground"),
    ParamSpec("RTL_SPEED", ("service", "rtl_speed_mps"), 0.1, 10.0, "RTL: peak horizontal speed home, m/s"),
    # guided moves (fcs.guided; PX4's names): MAV_CMD_DO_REPOSITION's speed, MAV_CMD_DO_CHANGE_SPEED's limit
    ParamSpec("MPC_XY_CRUISE", ("service", "guided_speed_mps"), 0.1, 20.0, "default speed of a reposition, m/s"),
    ParamSpec("MPC_XY_VEL_MAX", ("service", "guided_speed_max_mps"), 0.5, 20.0,
              "highest speed a reposition or change speed may ask, m/s"),
    ParamSpec("NB_TIMEOUT_S", ("service", "neighbour_timeout_s"), 0.05, 30.0,
              "lockstep wait for neighbour states, wall s"),
    ParamSpec("GCS_FS_ACT", ("service", "gcs_failsafe_action"), 0, 2,
              "ground station link lost: 0 continue, 1 hold, 2 land", integer=True),
    ParamSpec("GCS_FS_TMO", ("service", "gcs_failsafe_timeout_s"), 1.0, 120.0,
              "ground station silence that counts as link lost, wall s"),
    ParamSpec("COM_RT_SKIP_MAX", ("service", "rt_skip_max_pct"), 0.0, 100.0,
              "real time: arming refused while the loop skipped more than this share of plant states "
              "in the last 2 s, %"),
    # the safety envelope (fcs.envelope; PX4's GF_* in spirit): altitudes above the ground (NED z = 0)
    ParamSpec("GF_ALT_MIN", ("service", "gf_alt_min_m"), 0.0, 100.0,
              "floor outside takeoff and landing, m above ground"),
    ParamSpec("GF_ALT_MAX", ("service", "gf_alt_max_m"), 1.0, 500.0, "ceiling, m above ground"),
    ParamSpec("GF_MAX_HOR_DIST", ("service", "gf_max_hor_dist_m"), 1.0, 10000.0,
              "horizontal fence around home (NED origin), m"),
    ParamSpec("GF_MIN_SEP", ("service", "gf_min_sep_m"), 0.0, 50.0, "minimum separation from a neighbour, m"),
    ParamSpec("GF_ACTION", ("service", "gf_action"), 0, 3,
              "envelope breach: 0 warn, 1 hold inside, 2 land, 3 return to launch", integer=True),
)

SERVICE_DEFAULTS: dict[str, float] = {
    "variant": 0.0,
    "takeoff_alt_m": 10.0,
    "takeoff_speed_mps": 1.0,
    "land_speed_mps": 0.7,
    "rtl_return_alt_m": 5.0,
    "rtl_speed_mps": 2.0,
    "guided_speed_mps": 2.0,
    "guided_speed_max_mps": 10.0,
    "neighbour_timeout_s": 2.0,
    "gcs_failsafe_action": 0.0,
    "gcs_failsafe_timeout_s": 5.0,
    "rt_skip_max_pct": 5.0,
    "gf_alt_min_m": 1.0,
    "gf_alt_max_m": 120.0,
    "gf_max_hor_dist_m": 1000.0,
    "gf_min_sep_m": 0.5,  # as the closest two formation slots may be (fcs.formation_change.MIN_SEPARATION_M)
    "gf_action": 1.0,
}

#: The virtual leader's parameters (``("leader", key)`` paths), in the order PARAM_REQUEST_LIST reports them: what
#: it flies (fcs.leader). The GF_* limits apply to its setpoints, paths and mission items.
LEADER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("LDR_SPEED", ("leader", "speed_mps"), 0.1, 20.0,
              "peak speed of setpoint moves and mission legs until a DO_CHANGE_SPEED, m/s"),
    ParamSpec("GF_ALT_MIN", ("leader", "gf_alt_min_m"), 0.0, 100.0,
              "floor of the leader's reference (mission LAND comes down to it), m above ground"),
    ParamSpec("GF_ALT_MAX", ("leader", "gf_alt_max_m"), 1.0, 500.0,
              "ceiling of the leader's reference, m above ground"),
    ParamSpec("GF_MAX_HOR_DIST", ("leader", "gf_max_hor_dist_m"), 1.0, 10000.0,
              "horizontal fence around home (NED origin), m"),
)

LEADER_DEFAULTS: dict[str, float] = {
    "speed_mps": 1.0,
    "gf_alt_min_m": 1.0,
    "gf_alt_max_m": 120.0,
    "gf_max_hor_dist_m": 1000.0,
}
assert all(len(p.name) <= 16 for p in LEADER_PARAMS) and {p.path[1] for p in LEADER_PARAMS} == set(LEADER_DEFAULTS)

#: The parameters by name.
BY_NAME: dict[str, ParamSpec] = {p.name: p for p in PARAMS}
assert all(len(p.name) <= 16 for p in PARAMS)


def get_path(tree: dict, path: tuple[str, ...]) -> Any:
    """The value at ``path`` (a :attr:`ParamSpec.path`) of a parameter tree."""
    node: Any = tree
    for key in path[:-1]:
        node = node[key]
    last = path[-1]
    if last.endswith("]"):
        key, index = last[:-1].split("[")
        return node[key][int(index)]
    return node[last]


def set_path(tree: dict, path: tuple[str, ...], value: float) -> None:
    """Set the value at ``path`` (a :attr:`ParamSpec.path`) of a parameter tree, in place."""
    node: Any = tree
    for key in path[:-1]:
        node = node.setdefault(key, {})
    last = path[-1]
    if last.endswith("]"):
        key, index = last[:-1].split("[")
        node[key] = list(node[key])
        node[key][int(index)] = value
    else:
        node[last] = value


def default_tree() -> dict[str, Any]:
    """The parameter tree with no change: ``{"controller": the reference controller table, "service": defaults}``."""
    return {"controller": controller_tree(None), "service": dict(SERVICE_DEFAULTS)}


def default_values() -> dict[str, float]:
    """Every parameter's default value, by name, in the order of :data:`PARAMS`."""
    tree = default_tree()
    return {p.name: float(get_path(tree, p.path)) for p in PARAMS}

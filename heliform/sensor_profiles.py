"""Sensor profiles: the noise figures of a vehicle's IMU, GNSS, barometer and magnetometer, as data.

The profiles live in ``heliform/data/sensors.toml``, one table per profile (``truth``, ``rtk``,
``standard``), with sub-tables ``imu``, ``gnss``, ``baro`` and ``mag``. The world's sensor models
(``sitl.sensors``) draw samples from them and the onboard estimator (``fcs.control.estimator``)
takes its noise model from the same figures. Every field is optional (default 0, i.e. exact);
a misspelt, mistyped or out-of-range field raises :class:`heliform.config.ConfigError` naming the
field and its line.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from heliform.config import ConfigError, Table

__all__ = [
    "PREROLL_S",
    "SENSOR_STREAM",
    "BaroProfile",
    "GnssProfile",
    "ImuProfile",
    "MagProfile",
    "SensorProfile",
    "available_sensor_profiles",
    "load_sensor_profile",
    "parse_sensor_profiles",
]

#: The sensors' clock starts this long before the scenario's t = 0, s: the world holds every vehicle at
#: its start state meanwhile and the onboard estimators align on it (fcs.control.sensing).
PREROLL_S = 1.0
#: Second word of every sensor seed ``SeedSequence([seed, SENSOR_STREAM, follower index])``, so the
#: sensors' streams differ from the disturbances'.
SENSOR_STREAM = 17

#: Earth field near the default home (sitl.hil_link.MAG_NED_GAUSS), gauss NED.
DEFAULT_EARTH_FIELD = (0.21523, 0.00771, 0.42741)


@dataclass(frozen=True)
class ImuProfile:
    """IMU figures, body FRD, per axis.

    Attributes
    ----------
    gyro_noise_density : float
        Rate white noise, rad/s/sqrt(Hz).
    gyro_bias_walk : float
        Rate bias random walk, rad/s/sqrt(s).
    gyro_bias_sigma : float
        Turn-on bias, 1 sigma, rad/s.
    gyro_scale_sigma : float
        Scale-factor error, 1 sigma, 1 (0.005 = 0.5 %).
    gyro_range : float
        Saturation, rad/s; 0 = none.
    accel_noise_density, accel_bias_walk, accel_bias_sigma, accel_scale_sigma, accel_range : float
        The same for the specific force: m/s^2/sqrt(Hz), m/s^2/sqrt(s), m/s^2, 1, m/s^2.
    rotor_hz : float
        Frequency of the rotor-vibration tone, Hz (0 = none).
    vibration_accel, vibration_gyro : float
        Amplitude of the tone per axis, m/s^2 and rad/s.
    """

    gyro_noise_density: float = 0.0
    gyro_bias_walk: float = 0.0
    gyro_bias_sigma: float = 0.0
    gyro_scale_sigma: float = 0.0
    gyro_range: float = 0.0
    accel_noise_density: float = 0.0
    accel_bias_walk: float = 0.0
    accel_bias_sigma: float = 0.0
    accel_scale_sigma: float = 0.0
    accel_range: float = 0.0
    rotor_hz: float = 0.0
    vibration_accel: float = 0.0
    vibration_gyro: float = 0.0


@dataclass(frozen=True)
class GnssProfile:
    """GNSS receiver figures.

    Attributes
    ----------
    rate_hz : float
        Fix rate, Hz (> 0).
    latency_s : float
        Delay from the fix's time of validity to its delivery, s.
    horizontal_sigma, vertical_sigma : float
        White position noise per axis, m.
    horizontal_markov_sigma, vertical_markov_sigma : float
        Steady-state sigma of the first-order Gauss-Markov position error, m.
    markov_tau_s : float
        Its correlation time, s (> 0 when a Markov sigma is set).
    velocity_sigma : float
        White NED velocity noise per axis, m/s.
    fix_type : int
        MAVLink GPS_FIX_TYPE reported (3 = 3D, 6 = RTK fixed).
    satellites : int
        Satellites reported.
    dropout_rate_hz : float
        Rate of random outages, 1/s (0 = none).
    dropout_mean_s : float
        Mean duration of a random outage, s (exponentially distributed).
    outages : tuple of (float, float)
        Scheduled outages ``(start_s, end_s)``.
    """

    rate_hz: float = 10.0
    latency_s: float = 0.0
    horizontal_sigma: float = 0.0
    vertical_sigma: float = 0.0
    horizontal_markov_sigma: float = 0.0
    vertical_markov_sigma: float = 0.0
    markov_tau_s: float = 0.0
    velocity_sigma: float = 0.0
    fix_type: int = 3
    satellites: int = 12
    dropout_rate_hz: float = 0.0
    dropout_mean_s: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class BaroProfile:
    """Barometer figures: altitude white noise (m), drift random walk (m/sqrt(s)), first-order lag (s), rate (Hz)."""

    noise_sigma: float = 0.0
    drift_walk: float = 0.0
    tau_s: float = 0.0
    rate_hz: float = 50.0


@dataclass(frozen=True)
class MagProfile:
    """Magnetometer figures: white noise (gauss), hard-iron 1 sigma (gauss), earth field NED (gauss), rate (Hz)."""

    noise_sigma: float = 0.0
    hard_iron_sigma: float = 0.0
    earth_field: tuple[float, float, float] = DEFAULT_EARTH_FIELD
    rate_hz: float = 50.0


@dataclass(frozen=True)
class SensorProfile:
    """One named profile: ``exact`` (truth) or the four sensors' figures."""

    name: str
    description: str = ""
    exact: bool = False
    imu: ImuProfile = field(default_factory=ImuProfile)
    gnss: GnssProfile = field(default_factory=GnssProfile)
    baro: BaroProfile = field(default_factory=BaroProfile)
    mag: MagProfile = field(default_factory=MagProfile)


_SECTIONS = {"imu": ImuProfile, "gnss": GnssProfile, "baro": BaroProfile, "mag": MagProfile}
_POSITIVE = {"rate_hz"}  # must be > 0; all other numbers >= 0


def _parse_section(table: Table, cls: type) -> object:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    table.reject_unknown(set(fields))
    values: dict[str, object] = {}
    for name, f in fields.items():
        if name not in table:
            continue
        if name == "outages":
            rows = table.matrix(name)
            if rows and len(rows[0]) != 2:
                raise table.error(name, "rows must be [start_s, end_s]")
            for start, end in rows:
                if not 0.0 <= start < end:
                    raise table.error(name, f"[{start}, {end}]: must satisfy 0 <= start < end")
            values[name] = tuple((start, end) for start, end in rows)
        elif name == "earth_field":
            values[name] = tuple(table.vector(name, length=3))
        elif f.type == "int":
            values[name] = table.integer(name, ge=0)
        elif name in _POSITIVE:
            values[name] = table.number(name, gt=0.0)
        else:
            values[name] = table.number(name, ge=0.0)
    section = cls(**values)
    markov = cls is GnssProfile and (section.horizontal_markov_sigma > 0 or section.vertical_markov_sigma > 0)
    if markov and section.markov_tau_s <= 0:
        raise table.error("markov_tau_s", "must be > 0 when a Markov sigma is set")
    return section


def parse_sensor_profiles(root: Table) -> dict[str, SensorProfile]:
    """Validate a parsed sensor-profile file.

    Parameters
    ----------
    root : Table
        The whole file; each top-level table is one profile.

    Returns
    -------
    dict of str to SensorProfile
        By profile name, in file order.

    Raises
    ------
    ConfigError
        A misspelt, mistyped or out-of-range field, named with its line.
    """
    profiles: dict[str, SensorProfile] = {}
    for name in list(root.data):
        table = root.table(name)
        table.reject_unknown({"description", "exact", *_SECTIONS})
        sections = {key: _parse_section(table.table(key, required=False), cls) for key, cls in _SECTIONS.items()}
        profiles[name] = SensorProfile(
            name=name,
            description=table.string("description", default=""),
            exact=table.boolean("exact", default=False),
            **sections,
        )
    return profiles


def available_sensor_profiles() -> list[str]:
    """Names of the shipped profiles (``heliform/data/sensors.toml``)."""
    return list(_shipped())


def _shipped() -> dict[str, SensorProfile]:
    text = (resources.files("heliform") / "data" / "sensors.toml").read_text(encoding="utf-8")
    return parse_sensor_profiles(Table.from_text(text, source="data/sensors.toml"))


def load_sensor_profile(name: str = "truth", path: str | Path | None = None) -> SensorProfile:
    """One profile by name, from the shipped file or from ``path``.

    Raises
    ------
    ConfigError
        Unknown name, unreadable file or invalid content.
    """
    profiles = parse_sensor_profiles(Table.from_file(path)) if path is not None else _shipped()
    if name not in profiles:
        source = str(path) if path is not None else "data/sensors.toml"
        raise ConfigError(source, None, "", f"unknown sensor profile {name!r} (has: {', '.join(profiles)})")
    return profiles[name]

"""Local NED <-> geodetic, flat-earth around a home point (what SITL position messages need).

Good to centimetres within a few kilometres of home, which is all a SITL fleet flies.
"""

from __future__ import annotations

import math

__all__ = ["EARTH_RADIUS_M", "geodetic_to_ned", "ned_to_geodetic"]

EARTH_RADIUS_M = 6_378_137.0


def ned_to_geodetic(p_ned, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of a point ``p_ned (3,)`` m from home."""
    lat = home_lat_deg + math.degrees(p_ned[0] / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(p_ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return lat, lon, home_alt_m - p_ned[2]


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, home_lat_deg: float, home_lon_deg: float,
                    home_alt_m: float) -> tuple[float, float, float]:
    """Inverse of :func:`ned_to_geodetic`."""
    north = math.radians(lat_deg - home_lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home_lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))
    return north, east, home_alt_m - alt_m

"""The one module that converts between frames.

- **valley frame**: x along the valley, y across it (+y 90 degrees to the left of +x), metres; headings
  counter-clockwise from +x (the paper's frame);
- **local NED**: north, east, down from the home/origin point, metres; yaw clockwise from north (MAVLink's
  LOCAL_NED, ATTITUDE.yaw, the yaw of SET_POSITION_TARGET_LOCAL_NED);
- **geodetic**: WGS84 latitude and longitude, altitude above home (GLOBAL_POSITION_INT).

A :class:`Site` places the valley on the Earth: the geodetic origin of the valley frame, the bearing of its
+x axis (degrees clockwise from north) and the flight altitude above home. Geodetic conversion uses a local
tangent plane (equirectangular about the origin), accurate to centimetres over the few kilometres a
valley mission spans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.core.geometry import wrap

FloatArray = npt.NDArray[np.float64]

EARTH_RADIUS_M = 6_378_137.0  # WGS84 equatorial radius


@dataclass(frozen=True)
class Site:
    origin_lat_deg: float = -35.363261  # ArduPilot SITL's default home (CMAC, Canberra)
    origin_lon_deg: float = 149.165230
    bearing_deg: float = 0.0  # of the valley's +x axis, clockwise from north
    altitude_m: float = 10.0  # flight altitude above home

    @property
    def _b(self) -> tuple[float, float]:
        b = math.radians(self.bearing_deg)
        return math.cos(b), math.sin(b)


def valley_to_ned(site: Site, x_m: FloatArray | float, y_m: FloatArray | float) -> tuple[FloatArray, FloatArray]:
    """(north, east) of valley points."""
    c, s = site._b
    x, y = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
    return x * c + y * s, x * s - y * c


def ned_to_valley(site: Site, north_m: FloatArray | float, east_m: FloatArray | float) -> tuple[FloatArray, FloatArray]:
    """(x, y) in the valley frame of NED points."""
    c, s = site._b
    n, e = np.asarray(north_m, dtype=float), np.asarray(east_m, dtype=float)
    return n * c + e * s, n * s - e * c


def heading_to_yaw(site: Site, heading_rad: FloatArray | float) -> FloatArray:
    """Valley heading (CCW from +x) to NED yaw (CW from north), in [-pi, pi)."""
    return wrap(math.radians(site.bearing_deg) - np.asarray(heading_rad, dtype=float))


def yaw_to_heading(site: Site, yaw_rad: FloatArray | float) -> FloatArray:
    """NED yaw (CW from north) to valley heading (CCW from +x), in [-pi, pi)."""
    return wrap(math.radians(site.bearing_deg) - np.asarray(yaw_rad, dtype=float))


def velocity_ned(
    site: Site, heading_rad: FloatArray | float, speed_m_s: FloatArray | float
) -> tuple[FloatArray, FloatArray]:
    """(v_north, v_east) of a valley-frame heading and speed."""
    yaw = heading_to_yaw(site, heading_rad)
    v = np.asarray(speed_m_s, dtype=float)
    return v * np.cos(yaw), v * np.sin(yaw)


def ned_to_geodetic(
    site: Site, north_m: FloatArray | float, east_m: FloatArray | float
) -> tuple[FloatArray, FloatArray]:
    """(lat_deg, lon_deg) of NED points about the site's origin."""
    lat0 = math.radians(site.origin_lat_deg)
    n, e = np.asarray(north_m, dtype=float), np.asarray(east_m, dtype=float)
    lat = site.origin_lat_deg + np.degrees(n / EARTH_RADIUS_M)
    lon = site.origin_lon_deg + np.degrees(e / (EARTH_RADIUS_M * math.cos(lat0)))
    return lat, lon


def geodetic_to_ned(
    site: Site, lat_deg: FloatArray | float, lon_deg: FloatArray | float
) -> tuple[FloatArray, FloatArray]:
    """(north, east) of geodetic points about the site's origin."""
    lat0 = math.radians(site.origin_lat_deg)
    lat, lon = np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float)
    dlon = (lon - site.origin_lon_deg + 180.0) % 360.0 - 180.0  # across the antimeridian
    return np.radians(lat - site.origin_lat_deg) * EARTH_RADIUS_M, np.radians(dlon) * EARTH_RADIUS_M * math.cos(lat0)

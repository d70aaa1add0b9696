"""Geodetic <-> local conversion around an origin, for .plan import and for telemetry.

The local frame is ENU: x east, y north, z up [m], the thesis's inertial frame I (z up,
g = [0, 0, -g]). `LocalFrame(lat0, lon0, alt0)` places its origin at latitude/longitude [deg]
and altitude alt0 [m]; conversion uses the WGS-84 ellipsoid (`pymap3d.geodetic2enu` /
`enu2geodetic`). Altitudes are taken as heights above one datum (the .plan's AMSL altitudes are
used as they are): over a mission's few hundred metres the geoid-ellipsoid offset is the same for
the origin and every point, so local z = altitude - alt0 holds to millimetres.

Headings: a compass heading (degrees clockwise from north, as in MAVLink mission items) and the
yaw psi of the thesis (radians counter-clockwise from the x axis = east, about z up) are related
by psi = pi/2 - heading. Conversion to MAVLink's NED/FRD frames is not done here (see bridge).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pymap3d


@dataclasses.dataclass(frozen=True)
class LocalFrame:
    """ENU frame with origin at lat0 [deg], lon0 [deg], alt0 [m]."""

    lat0: float
    lon0: float
    alt0: float = 0.0

    def __post_init__(self):
        check_geodetic(self.lat0, self.lon0, self.alt0)

    def to_local(self, lat, lon, alt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_east, y_north, z_up) [m] of points at lat, lon [deg], alt [m] (scalars or arrays)."""
        east, north, up = pymap3d.geodetic2enu(lat, lon, alt, self.lat0, self.lon0, self.alt0, deg=True)
        return np.asarray(east, dtype=float), np.asarray(north, dtype=float), np.asarray(up, dtype=float)

    def to_geodetic(self, x, y, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat [deg], lon [deg], alt [m]) of local points x east, y north, z up [m]."""
        lat, lon, alt = pymap3d.enu2geodetic(x, y, z, self.lat0, self.lon0, self.alt0, deg=True)
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float), np.asarray(alt, dtype=float)


def check_geodetic(lat: float, lon: float, alt: float) -> None:
    """Raise ValueError unless -90 <= lat <= 90, -180 <= lon <= 180 [deg] and alt [m] is finite."""
    for name, value in (("latitude", lat), ("longitude", lon), ("altitude", alt)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not -90.0 <= lat <= 90.0:
        raise ValueError(f"latitude must be within [-90, 90] deg, got {lat!r}")
    if not -180.0 <= lon <= 180.0:
        raise ValueError(f"longitude must be within [-180, 180] deg, got {lon!r}")


def heading_to_psi(heading_deg: float) -> float:
    """Yaw psi [rad] (ccw from east, z up) of a compass heading [deg] (cw from north)."""
    return math.pi / 2.0 - math.radians(heading_deg)


def psi_to_heading(psi: float) -> float:
    """Compass heading [deg] in [0, 360) of a yaw psi [rad] (ccw from east, z up)."""
    return (90.0 - math.degrees(psi)) % 360.0

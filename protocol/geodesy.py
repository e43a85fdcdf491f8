"""The scenario's frame on the Earth: a local tangent plane at a geodetic origin.

The world frame is NED (``protocol.vehicle``): x north, y east, z down, in metres from a
surface corner, which sits at ``[world] origin_deg`` (latitude, longitude) at sea level.
The offset is ArduPilot's (``Location::offset``), so a ground station maps it as it maps
ArduSub: a degree of latitude is ``2 pi R / 360`` metres on the WGS-84 equatorial radius
R, a degree of longitude that times ``cos(latitude)``. Against the ellipsoid that is off
by a few parts in a thousand (30 cm in 100 m at 40 degrees north), the same for every
robot; no map reads finer. Pure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial, as ArduPilot's LATLON_TO_M
M_PER_DEG = 2.0 * math.pi * EARTH_RADIUS_M / 360.0


def to_geodetic(origin_deg: Sequence[float], ned_m: Sequence[float]) -> tuple[float, float, float]:
    """(latitude deg, longitude deg, altitude m above sea level) of a world-frame point."""
    lat0, lon0 = float(origin_deg[0]), float(origin_deg[1])
    north, east, down = (float(v) for v in ned_m)
    lat = lat0 + north / M_PER_DEG
    lon = lon0 + east / (M_PER_DEG * math.cos(math.radians(lat0)))
    return lat, lon, -down


def e7(degrees: float) -> int:
    """Degrees as MAVLink's int32 degE7."""
    return round(degrees * 1e7)

"""The world frame on the Earth (protocol/geodesy.py), against pymavlink's own distance."""

from __future__ import annotations

import math

import pytest
from pymavlink.mavextra import distance_lat_lon

from protocol.geodesy import M_PER_DEG, e7, to_geodetic

ORIGIN = (39.9990, 116.2640)


def test_the_corner_is_the_origin_at_sea_level_and_depth_is_negative_altitude():
    assert to_geodetic(ORIGIN, (0.0, 0.0, 0.0)) == (*ORIGIN, 0.0)
    assert to_geodetic(ORIGIN, (0.0, 0.0, 25.0))[2] == -25.0


@pytest.mark.parametrize("ned", [(100.0, 0.0, 0.0), (0.0, 100.0, 0.0), (300.0, -400.0, 50.0)])
def test_offsets_measure_as_metres_by_pymavlinks_haversine(ned):
    # pymavlink's sphere has the mean radius, 6371 km, ours ArduPilot's 6378.137 km
    lat, lon, _ = to_geodetic(ORIGIN, ned)
    d = distance_lat_lon(ORIGIN[0], ORIGIN[1], lat, lon)
    assert d == pytest.approx(math.hypot(ned[0], ned[1]) * 6371000 / 6378137, rel=1e-4)


def test_north_is_latitude_east_longitude_shrinking_with_latitude():
    lat, lon, _ = to_geodetic((60.0, 10.0), (M_PER_DEG, M_PER_DEG, 0.0))
    assert lat == pytest.approx(61.0) and lon == pytest.approx(12.0)  # cos 60 = 1/2
    assert e7(lat) == 610000000 and e7(-0.00000004) == 0

"""Frame and unit round trips (property tests)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from guidance.frames import (
    GeodeticOrigin,
    compass_deg_to_enu_yaw_rad,
    compass_rad_to_enu_yaw_rad,
    enu_m_to_geodetic,
    enu_to_ned,
    enu_yaw_rad_to_compass_deg,
    enu_yaw_rad_to_compass_rad,
    geodetic_to_enu_m,
    ned_to_enu,
    rotate_into_frame,
)


def test_compass_conventions() -> None:
    # North is ENU yaw pi/2, east is 0, heading 180 (south) is -pi/2.
    np.testing.assert_allclose(
        compass_deg_to_enu_yaw_rad([0.0, 90.0, 180.0]), [np.pi / 2, 0, -np.pi / 2]
    )


@given(st.floats(0.0, 359.999))
def test_compass_round_trip(heading_deg: float) -> None:
    back = enu_yaw_rad_to_compass_deg(compass_deg_to_enu_yaw_rad(heading_deg))
    assert float(back) == pytest.approx(heading_deg, abs=1e-9)
    rad = np.deg2rad(heading_deg)
    assert float(enu_yaw_rad_to_compass_rad(compass_rad_to_enu_yaw_rad(rad))) == pytest.approx(
        rad, abs=1e-9
    )


@given(st.tuples(*[st.floats(-1e3, 1e3)] * 3))
def test_ned_enu_round_trip(v: tuple[float, float, float]) -> None:
    np.testing.assert_allclose(enu_to_ned(ned_to_enu(v)), v)
    assert ned_to_enu([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]


@given(
    lat=st.floats(-80, 80),
    lon=st.floats(-179, 179),
    offset=st.tuples(st.floats(-2e4, 2e4), st.floats(-2e4, 2e4), st.floats(-500, 3000)),
)
def test_geodetic_round_trip(lat: float, lon: float, offset: tuple[float, float, float]) -> None:
    origin = GeodeticOrigin(np.deg2rad(lat), np.deg2rad(lon), 100.0)
    la, lo, h = enu_m_to_geodetic(offset, origin)
    back = geodetic_to_enu_m(la, lo, h, origin)
    np.testing.assert_allclose(back, offset, atol=1e-4)


def test_one_degree_of_latitude_is_about_111_km() -> None:
    origin = GeodeticOrigin(np.deg2rad(45.0), 0.0, 0.0)
    enu = geodetic_to_enu_m(np.deg2rad(45.001), 0.0, 0.0, origin)
    assert float(enu[1]) == pytest.approx(111.13, abs=0.05)  # m per 0.001 deg at 45 N


def test_rotate_into_frame() -> None:
    # A frame whose x axis points north sees a north vector as +x.
    np.testing.assert_allclose(rotate_into_frame([0.0, 1.0], np.pi / 2), [1.0, 0.0], atol=1e-12)

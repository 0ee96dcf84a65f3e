"""World frames, headings and geodetic coordinates: every conversion in one place.

The guidance mathematics works in a local ENU (east, north, up) tangent plane,
as the paper's x-y plane: x is east, y is north, and the heading angle theta is
measured from east, counter-clockwise (the paper's (14)). Aviation and MAVLink
use NED and compass headings (from north, clockwise). This module is the only
place those meet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# WGS84 ellipsoid.
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

STANDARD_GRAVITY_M_S2 = 9.80665
"""Standard gravity (the one value every module uses: bank for a turn rate, and back), m/s^2."""


def enu_to_ned_turn_rate_rad_s(omega_enu_rad_s: ArrayLike) -> FloatArray:
    """The law's turn rate (ENU: counter-clockwise positive, the paper's omega) as the
    autopilots' turn rate (NED yaw sense: positive to the right), rad/s, any shape."""
    return np.negative(np.asarray(omega_enu_rad_s, dtype=float))


def ned_to_enu_turn_rate_rad_s(turn_rate_ned_rad_s: ArrayLike) -> FloatArray:
    """An autopilot's turn rate (positive to the right) as the law's ENU omega, rad/s."""
    return np.negative(np.asarray(turn_rate_ned_rad_s, dtype=float))


def bank_for_turn_rad(speed_m_s: ArrayLike, turn_rate_ned_rad_s: ArrayLike) -> FloatArray:
    """Bank of a coordinated turn at ``turn_rate_ned_rad_s`` (positive right) and speed,
    phi = atan(V r / g), rad (positive right wing down)."""
    v = np.asarray(speed_m_s, dtype=float)
    return np.arctan(v * np.asarray(turn_rate_ned_rad_s, dtype=float) / STANDARD_GRAVITY_M_S2)


def turn_rate_for_bank_rad_s(bank_rad: ArrayLike, speed_m_s: ArrayLike) -> FloatArray:
    """Turn rate of a coordinated turn at ``bank_rad`` (positive right), r = g tan(phi) / V,
    rad/s, positive right (the inverse of :func:`bank_for_turn_rad`)."""
    v = np.asarray(speed_m_s, dtype=float)
    return STANDARD_GRAVITY_M_S2 * np.tan(np.asarray(bank_rad, dtype=float)) / v


def compass_deg_to_enu_yaw_rad(heading_deg: ArrayLike) -> FloatArray:
    """Compass heading (degrees from north, clockwise) to ENU yaw (rad from east, CCW)."""
    return np.asarray(wrap_angle_rad(np.deg2rad(90.0 - np.asarray(heading_deg, dtype=float))))


def enu_yaw_rad_to_compass_deg(yaw_rad: ArrayLike) -> FloatArray:
    """ENU yaw (rad from east, CCW) to compass heading in degrees, in [0, 360)."""
    return np.asarray(np.mod(90.0 - np.rad2deg(np.asarray(yaw_rad, dtype=float)), 360.0))


def compass_rad_to_enu_yaw_rad(heading_rad: ArrayLike) -> FloatArray:
    """Compass heading (rad from north, clockwise; NED yaw) to ENU yaw (rad)."""
    return np.asarray(wrap_angle_rad(np.pi / 2.0 - np.asarray(heading_rad, dtype=float)))


def enu_yaw_rad_to_compass_rad(yaw_rad: ArrayLike) -> FloatArray:
    """ENU yaw (rad) to compass heading (NED yaw) in rad, in [0, 2 pi)."""
    return np.asarray(np.mod(np.pi / 2.0 - np.asarray(yaw_rad, dtype=float), 2.0 * np.pi))


def wrap_angle_rad(angle_rad: ArrayLike) -> FloatArray:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=float)
    return np.asarray(np.mod(a + np.pi, 2.0 * np.pi) - np.pi)


def unit_vector(yaw_rad: ArrayLike) -> FloatArray:
    """Unit vectors (..., 2) along ENU yaw angles (...,): [cos, sin]."""
    a = np.asarray(yaw_rad, dtype=float)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def ned_to_enu(vector_ned: ArrayLike) -> FloatArray:
    """(..., 3) NED vectors to ENU: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(vector_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(vector_enu: ArrayLike) -> FloatArray:
    """(..., 3) ENU vectors to NED: (e, n, u) -> (n, e, -u)."""
    v = np.asarray(vector_enu, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


@dataclass(frozen=True)
class GeodeticOrigin:
    """The geodetic point at which a local ENU tangent plane is attached."""

    latitude_rad: float
    """Geodetic latitude of the origin, rad (WGS84)."""
    longitude_rad: float
    """Longitude of the origin, rad."""
    altitude_m: float = 0.0
    """Height of the origin above the WGS84 ellipsoid, m (treated as MSL here)."""


def geodetic_to_ecef_m(
    latitude_rad: ArrayLike, longitude_rad: ArrayLike, altitude_m: ArrayLike
) -> FloatArray:
    """WGS84 geodetic coordinates to ECEF, (..., 3) in metres."""
    lat = np.asarray(latitude_rad, dtype=float)
    lon = np.asarray(longitude_rad, dtype=float)
    h = np.asarray(altitude_m, dtype=float)
    sin_lat = np.sin(lat)
    radius_n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat**2)
    x = (radius_n + h) * np.cos(lat) * np.cos(lon)
    y = (radius_n + h) * np.cos(lat) * np.sin(lon)
    z = (radius_n * (1.0 - WGS84_E2) + h) * sin_lat
    # Filled in place rather than stacked: the same values at half the cost on the
    # guidance node's few-neighbour arrays.
    out = np.empty((*np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z)), 3))
    out[..., 0] = x
    out[..., 1] = y
    out[..., 2] = z
    return out


def _enu_rotation(origin: GeodeticOrigin) -> FloatArray:
    """Rows are the ENU unit vectors at the origin, in ECEF."""
    sl, cl = np.sin(origin.latitude_rad), np.cos(origin.latitude_rad)
    so, co = np.sin(origin.longitude_rad), np.cos(origin.longitude_rad)
    return np.array(
        [
            [-so, co, 0.0],
            [-sl * co, -sl * so, cl],
            [cl * co, cl * so, sl],
        ]
    )


def geodetic_to_enu_m(
    latitude_rad: ArrayLike,
    longitude_rad: ArrayLike,
    altitude_m: ArrayLike,
    origin: GeodeticOrigin,
) -> FloatArray:
    """Geodetic coordinates to the local ENU tangent plane at ``origin``, (..., 3) in m."""
    ecef = geodetic_to_ecef_m(latitude_rad, longitude_rad, altitude_m)
    ecef0 = geodetic_to_ecef_m(origin.latitude_rad, origin.longitude_rad, origin.altitude_m)
    return np.asarray((ecef - ecef0) @ _enu_rotation(origin).T)


def enu_m_to_geodetic(
    enu_m: ArrayLike, origin: GeodeticOrigin
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Local ENU (..., 3) at ``origin`` back to (latitude_rad, longitude_rad, altitude_m).

    Uses Bowring's closed form followed by two fixed-point refinements, which is
    accurate to well under a millimetre within tens of kilometres of the origin.
    """
    enu = np.asarray(enu_m, dtype=float)
    ecef0 = geodetic_to_ecef_m(origin.latitude_rad, origin.longitude_rad, origin.altitude_m)
    ecef = ecef0 + enu @ _enu_rotation(origin)
    x, y, z = ecef[..., 0], ecef[..., 1], ecef[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    for _ in range(5):
        radius_n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - radius_n
        lat = np.arctan2(z, p * (1.0 - WGS84_E2 * radius_n / (radius_n + h)))
    radius_n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    h = p / np.cos(lat) - radius_n
    return np.asarray(lat), np.asarray(lon), np.asarray(h)


def rotate_into_frame(vectors: ArrayLike, frame_yaw_rad: float) -> FloatArray:
    """Express (..., 2) world vectors in a frame whose x axis is at ``frame_yaw_rad``."""
    v = np.asarray(vectors, dtype=float)
    c, s = np.cos(frame_yaw_rad), np.sin(frame_yaw_rad)
    x, y = v[..., 0], v[..., 1]
    out = np.empty((*v.shape[:-1], 2))
    out[..., 0] = c * x + s * y
    out[..., 1] = -s * x + c * y
    return out


# Flat-earth local NED about a reference point, on plain floats: the per-packet fast path
# of the MAVLink endpoint (LOCAL_POSITION_NED, ADS-B ranges and noise). Accurate to well
# under a metre over the few kilometres a formation spans; the WGS84 functions above are
# the exact ones.


def geodetic_to_ned_flat_m(
    latitude_rad: float,
    longitude_rad: float,
    altitude_msl_m: float,
    ref_latitude_rad: float,
    ref_longitude_rad: float,
    ref_altitude_msl_m: float,
) -> tuple[float, float, float]:
    """Position relative to a reference point in the local NED frame (m, flat earth)."""
    north_m = (latitude_rad - ref_latitude_rad) * WGS84_A_M
    east_m = (
        ((longitude_rad - ref_longitude_rad + math.pi) % (2.0 * math.pi) - math.pi)
        * WGS84_A_M
        * math.cos(ref_latitude_rad)
    )
    return north_m, east_m, ref_altitude_msl_m - altitude_msl_m


def ned_offset_to_geodetic_flat_rad(
    north_m: float, east_m: float, ref_latitude_rad: float, ref_longitude_rad: float
) -> tuple[float, float]:
    """Latitude and longitude (rad) of a horizontal NED offset from a reference point."""
    latitude_rad = ref_latitude_rad + north_m / WGS84_A_M
    longitude_rad = ref_longitude_rad + east_m / (WGS84_A_M * math.cos(ref_latitude_rad))
    return latitude_rad, longitude_rad


def horizontal_distance_flat_m(
    latitude_a_rad: float, longitude_a_rad: float, latitude_b_rad: float, longitude_b_rad: float
) -> float:
    """Flat-earth horizontal distance between two points (m)."""
    north_m, east_m, _ = geodetic_to_ned_flat_m(
        latitude_b_rad, longitude_b_rad, 0.0, latitude_a_rad, longitude_a_rad, 0.0
    )
    return math.hypot(north_m, east_m)

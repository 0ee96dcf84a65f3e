"""MAVLink scaled integers and local frames: the one place they are converted.

MAVLink carries angles of latitude/longitude in degE7, altitudes in mm, headings in
centidegrees (cdeg), speeds in cm/s and times in ms or us. Everything else in this
package is SI with radians; conversion to and from the wire happens only here.

Local frames (NED about the home position, flat earth for per-packet speed) are in
guidance/frames.py with every other frame conversion.
"""

from __future__ import annotations

import math

_DEG_PER_RAD = 180.0 / math.pi
_INT32_MAX = 2**31 - 1
_INT16_MAX = 2**15 - 1
_UINT16_MAX = 2**16 - 1


def _clamp_int(value: float, lo: int, hi: int) -> int:
    return max(lo, min(hi, round(value)))


def rad_to_degE7(angle_rad: float) -> int:
    """Latitude/longitude in radians to MAVLink degE7 (int32)."""
    return _clamp_int(angle_rad * _DEG_PER_RAD * 1e7, -_INT32_MAX - 1, _INT32_MAX)


def degE7_to_rad(angle_degE7: int) -> float:
    """MAVLink degE7 to radians."""
    return math.radians(angle_degE7 * 1e-7)


def m_to_mm(length_m: float) -> int:
    """Metres to MAVLink int32 millimetres."""
    return _clamp_int(length_m * 1000.0, -_INT32_MAX - 1, _INT32_MAX)


def mm_to_m(length_mm: float) -> float:
    """MAVLink millimetres to metres."""
    return length_mm / 1000.0


def m_s_to_cm_s_int16(speed_m_s: float) -> int:
    """Metres per second to a signed int16 cm/s field (GLOBAL_POSITION_INT vx, ADS-B)."""
    return _clamp_int(speed_m_s * 100.0, -_INT16_MAX - 1, _INT16_MAX)


def m_s_to_cm_s_uint16(speed_m_s: float) -> int:
    """Metres per second to an unsigned uint16 cm/s field (GPS_RAW_INT vel, ADS-B)."""
    return _clamp_int(speed_m_s * 100.0, 0, _UINT16_MAX - 1)


def cm_s_to_m_s(speed_cm_s: float) -> float:
    """MAVLink cm/s to metres per second."""
    return speed_cm_s / 100.0


def cdeg_to_rad(angle_cdeg: float) -> float:
    """MAVLink centidegrees to radians."""
    return math.radians(angle_cdeg / 100.0)


def heading_rad_to_cdeg(heading_rad: float) -> int:
    """Compass heading or course (rad, clockwise from north) to cdeg in [0, 36000)."""
    cdeg = round((math.degrees(heading_rad) % 360.0) * 100.0)
    return 0 if cdeg >= 36000 else cdeg


def heading_rad_to_deg_int(heading_rad: float) -> int:
    """Compass heading (rad) to the integer degrees [0, 360) of VFR_HUD."""
    deg = round(math.degrees(heading_rad) % 360.0)
    return 0 if deg >= 360 else deg


def fraction_to_percent(fraction: float) -> int:
    """A 0..1 fraction (throttle) to the integer percent of VFR_HUD, clamped."""
    return round(100.0 * min(max(fraction, 0.0), 1.0))


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def s_to_ms(time_s: float) -> int:
    """Seconds to an unsigned 32-bit millisecond counter (time_boot_ms wraps)."""
    return int(time_s * 1000.0) % (2**32)


def ms_to_s(time_ms: float) -> float:
    """Milliseconds (time_boot_ms) to seconds."""
    return time_ms / 1000.0


def s_to_us(time_s: float) -> int:
    """Seconds to microseconds (uint64 fields such as time_usec)."""
    return int(time_s * 1e6)


def s_to_ns(time_s: float) -> int:
    """Seconds to nanoseconds (TIMESYNC)."""
    return int(time_s * 1e9)


def us_to_s(time_us: float) -> float:
    """Microseconds to seconds."""
    return time_us * 1e-6


Quaternion = tuple[float, float, float, float]
"""(w, x, y, z), scalar first."""


def quaternion_to_euler_rad(
    q_wxyz: tuple[float, float, float, float],
) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX Tait-Bryan, NED body) of a quaternion (w, x, y, z)."""
    w, x, y, z = q_wxyz
    roll_rad = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch_rad = math.asin(sin_pitch)
    yaw_rad = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll_rad, pitch_rad, yaw_rad


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quaternion:
    """Quaternion (w, x, y, z) of roll, pitch, yaw (rad, ZYX Tait-Bryan)."""
    cr, sr = math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0)
    cp, sp = math.cos(pitch_rad / 2.0), math.sin(pitch_rad / 2.0)
    cy, sy = math.cos(yaw_rad / 2.0), math.sin(yaw_rad / 2.0)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )

"""Fly to a point and circle it: the one navigation of LOITER and of GUIDED without steering.

ArduPlane flies both with its L1 controller's loiter: towards the circle from outside,
out onto it from inside, then round it, with a bank demand limited only by the roll limit
(ROLL_LIMIT_DEG). Here the same behaviour comes from a vector field, the course to fly as
a function of where the aircraft is relative to the circle (Nelson et al., "Vector field
path following for miniature air vehicles", 2007), and a course controller with a
feed-forward of the circle's own turn:

    chi_d = gamma + lambda * (pi / 2 + atan(k * (d - R) / R))

with gamma the bearing of the aircraft from the centre, d its distance, R the radius and
lambda +1 clockwise (seen from above), -1 anticlockwise. Far outside, chi_d points at the
centre; on the circle it is the tangent; inside, it points outwards. The bank is
atan(a / g) for the lateral acceleration a, clipped to the roll limit, so a turn back
towards a destination behind the aircraft banks at the limit, as ArduPlane does.

Pure functions of the aircraft's state (NED, radians, SI); no clock, no MAVLink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from guidance.frames import STANDARD_GRAVITY_M_S2, geodetic_to_ned_flat_m
from mavlink_bridge.autopilot.vehicle import VehicleState
from mavlink_bridge.errors import MavlinkBridgeError

APPROACH_GAIN = 2.0
"""k of the vector field: how sharply the desired course turns from radial (far) to
tangential (on the circle); larger converges faster onto the circle."""
COURSE_GAIN_1_S = 0.6
"""Turn rate per radian of course error, 1/s (a course error of 90 degrees at 20 m/s
asks 19 m/s^2, a 62-degree bank: a turn-back is flown at the roll limit)."""
BANK_STEP_RAD = 1e-3
"""The bank command is rounded to this step (0.06 deg), so that it stays the same from
tick to tick on a steady circle and is not sent down anew."""


class LoiterError(MavlinkBridgeError, ValueError):
    """A loiter target has an out-of-range radius or a non-finite position."""


@dataclass(frozen=True)
class LoiterTarget:
    """A circle to fly: its centre (WGS84), altitude, radius and direction."""

    latitude_rad: float
    """Centre's latitude, rad."""
    longitude_rad: float
    """Centre's longitude, rad."""
    altitude_msl_m: float
    """Altitude to hold, m above mean sea level."""
    radius_m: float
    """Circle radius, m (> 0)."""
    clockwise: bool = True
    """Direction seen from above (ArduPlane: param4 = 0 of DO_REPOSITION, WP_LOITER_RAD > 0)."""

    def __post_init__(self) -> None:
        values = (self.latitude_rad, self.longitude_rad, self.altitude_msl_m, self.radius_m)
        if not all(math.isfinite(v) for v in values):
            raise LoiterError(f"loiter target has a non-finite value: {self}")
        if not self.radius_m > 0:
            raise LoiterError(f"loiter radius must be > 0 m, got {self.radius_m}")


def distance_to_centre_m(target: LoiterTarget, state: VehicleState) -> float:
    """Horizontal distance of the aircraft from the circle's centre, m (flat earth)."""
    north_m, east_m, _ = geodetic_to_ned_flat_m(
        state.latitude_rad,
        state.longitude_rad,
        0.0,
        target.latitude_rad,
        target.longitude_rad,
        0.0,
    )
    return math.hypot(north_m, east_m)


def loiter_bank_rad(target: LoiterTarget, state: VehicleState, roll_limit_rad: float) -> float:
    """Bank (NED, positive right) that flies the aircraft to the circle and round it, rad.

    ``roll_limit_rad`` bounds it (ArduPlane's ROLL_LIMIT_DEG).
    """
    north_m, east_m, _ = geodetic_to_ned_flat_m(
        state.latitude_rad,
        state.longitude_rad,
        0.0,
        target.latitude_rad,
        target.longitude_rad,
        0.0,
    )
    d = math.hypot(north_m, east_m)
    radius = target.radius_m
    sense = 1.0 if target.clockwise else -1.0
    gamma = math.atan2(east_m, north_m)
    desired_course = gamma + sense * (
        0.5 * math.pi + math.atan(APPROACH_GAIN * (d - radius) / radius)
    )
    north_v, east_v, _ = state.velocity_ned_m_s
    speed = max(math.hypot(north_v, east_v), 1.0)
    error = math.remainder(desired_course - state.course_rad, 2.0 * math.pi)
    # The circle's own turn, faded in near it, so that no course error is needed to hold it.
    near = max(0.0, 1.0 - abs(d - radius) / radius)
    lateral_m_s2 = speed * COURSE_GAIN_1_S * error + sense * near * speed * speed / radius
    bank = math.atan(lateral_m_s2 / STANDARD_GRAVITY_M_S2)
    bank = max(-roll_limit_rad, min(roll_limit_rad, bank))
    return round(bank / BANK_STEP_RAD) * BANK_STEP_RAD

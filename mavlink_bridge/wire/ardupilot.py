"""ArduPilot Plane's MAVLink specifics that the simulated autopilot, the guidance link and
the log decoder share: command ids outside the common dialect and the type masks of the
steering messages, with the test of which SET_POSITION_TARGET messages are the
velocity + yaw-rate form."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAV_CMD_GUIDED_CHANGE_SPEED = 43000
"""GUIDED airspeed target: param1 0 (airspeed), param2 m/s, param3 acceleration m/s^2."""
MAV_CMD_GUIDED_CHANGE_ALTITUDE = 43001
"""GUIDED altitude target in z."""
MAV_CMD_GUIDED_CHANGE_HEADING = 43002
"""GUIDED heading or course target: param1 0 course / 1 heading, param2 deg."""

ROLL_ONLY_TYPE_MASK = 198
"""SET_ATTITUDE_TARGET with the attitude used for roll only (128 + 64 + 4 + 2)."""
VELOCITY_YAW_RATE_TYPE_MASK = 1 | 2 | 4 | 64 | 128 | 256 | 1024
"""SET_POSITION_TARGET_LOCAL_NED with only velocity and yaw rate used (1479): position,
acceleration and yaw ignored."""
_VELOCITY_YAW_RATE_BITS = 8 | 16 | 32 | 2048
"""The ignore bits of vx, vy, vz and yaw_rate, clear when those fields are used."""

LOCAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_LOCAL_NED,
        mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
        mavlink.MAV_FRAME_BODY_NED,
        mavlink.MAV_FRAME_BODY_OFFSET_NED,
        mavlink.MAV_FRAME_BODY_FRD,
    }
)
"""Frames in which a SET_POSITION_TARGET_LOCAL_NED velocity is accepted."""


def is_velocity_yaw_rate_mask(type_mask: int) -> bool:
    """True if a SET_POSITION_TARGET type_mask uses velocity and yaw rate and nothing else."""
    return (
        type_mask & VELOCITY_YAW_RATE_TYPE_MASK == VELOCITY_YAW_RATE_TYPE_MASK
        and not type_mask & _VELOCITY_YAW_RATE_BITS
    )

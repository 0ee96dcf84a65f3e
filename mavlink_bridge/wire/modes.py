"""ArduPlane flight modes (HEARTBEAT custom_mode) and which of them the endpoint flies."""

from __future__ import annotations

from enum import IntEnum


class PlaneMode(IntEnum):
    """ArduPlane custom_mode numbers."""

    MANUAL = 0
    CIRCLE = 1
    STABILIZE = 2
    TRAINING = 3
    ACRO = 4
    FBWA = 5
    FBWB = 6
    CRUISE = 7
    AUTOTUNE = 8
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15


IMPLEMENTED_MODES = frozenset({PlaneMode.CRUISE, PlaneMode.LOITER, PlaneMode.GUIDED})
"""CRUISE holds heading, altitude and airspeed (the start mode); LOITER circles at
WP_LOITER_RAD; GUIDED obeys the steering commands. Other Plane modes are refused (FAILED)."""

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


class Px4MainMode(IntEnum):
    """PX4's custom main modes (``PX4_CUSTOM_MAIN_MODE_*`` of px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class Px4AutoSubMode(IntEnum):
    """PX4's AUTO sub-modes (``PX4_CUSTOM_SUB_MODE_AUTO_*``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


def px4_custom_mode(main: Px4MainMode, sub: int = 0) -> int:
    """HEARTBEAT custom_mode as PX4 packs it: main mode in bits 16..23, sub mode in bits
    24..31 (union px4_custom_mode); OFFBOARD is 6 << 16 = 393216."""
    return (int(main) << 16) | (int(sub) << 24)


def px4_main_mode(custom_mode: int) -> int:
    """The main mode number of a PX4 HEARTBEAT custom_mode (bits 16..23)."""
    return (int(custom_mode) >> 16) & 0xFF


def px4_mode_name(custom_mode: int) -> str:
    """A PX4 custom_mode by name: OFFBOARD, POSCTL, AUTO.LOITER, ..."""
    main = px4_main_mode(custom_mode)
    try:
        name = Px4MainMode(main).name
    except ValueError:
        return f"PX4 main mode {main}"
    if main == Px4MainMode.AUTO:
        sub = (int(custom_mode) >> 24) & 0xFF
        try:
            return f"AUTO.{Px4AutoSubMode(sub).name}"
        except ValueError:
            return f"AUTO.{sub}"
    return name

"""One decoder per MAVLink message type that more than one room reads.

The guidance node (:mod:`mavlink_bridge.companion.neighbours`), the live log follower and
the flight-log decoder (:mod:`mavlink_bridge.logs`) all read GLOBAL_POSITION_INT and
ADSB_VEHICLE through these functions, so a field is scaled and a sentinel handled in one
place. Scaled integers go through :mod:`mavlink_bridge.wire.units`. Frames: velocities
are NED (north, east, down) as MAVLink sends them; headings are compass (from north,
clockwise), rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from mavlink_bridge.wire import units

HEADING_UNKNOWN_CDEG = 65535
"""GLOBAL_POSITION_INT.hdg when the autopilot does not know its heading."""

ICAO_ADDRESS_BASE = 0xF00000
"""ICAO address of system id s is ICAO_ADDRESS_BASE + s (a block no real aircraft uses)."""


def icao_address(system_id: int) -> int:
    """The ICAO address the simulated ADS-B gives the aircraft of ``system_id``."""
    return ICAO_ADDRESS_BASE + system_id


def system_id_of_icao(address: int) -> int | None:
    """The system id behind a simulated ICAO address, or None outside the block."""
    system_id = address - ICAO_ADDRESS_BASE
    return system_id if 1 <= system_id <= 255 else None


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT in SI units."""

    time_boot_s: float
    """The sender's boot clock (time_boot_ms / 1000), s."""
    latitude_rad: float
    longitude_rad: float
    altitude_msl_m: float
    relative_altitude_m: float
    """Above home, m."""
    velocity_north_m_s: float
    velocity_east_m_s: float
    velocity_down_m_s: float
    heading_rad: float
    """Compass heading, rad; NaN when the sender does not know it."""

    @property
    def heading_or_track_rad(self) -> float:
        """The heading, or the ground track when the heading is unknown (compass, rad)."""
        if not math.isnan(self.heading_rad):
            return self.heading_rad
        return math.atan2(self.velocity_east_m_s, self.velocity_north_m_s)


def decode_global_position(message: Message) -> GlobalPosition:
    """A GLOBAL_POSITION_INT message to SI units."""
    return GlobalPosition(
        time_boot_s=units.ms_to_s(message.time_boot_ms),
        latitude_rad=units.degE7_to_rad(message.lat),
        longitude_rad=units.degE7_to_rad(message.lon),
        altitude_msl_m=units.mm_to_m(message.alt),
        relative_altitude_m=units.mm_to_m(message.relative_alt),
        velocity_north_m_s=units.cm_s_to_m_s(message.vx),
        velocity_east_m_s=units.cm_s_to_m_s(message.vy),
        velocity_down_m_s=units.cm_s_to_m_s(message.vz),
        heading_rad=(
            math.nan
            if message.hdg == HEADING_UNKNOWN_CDEG
            else units.cdeg_to_rad(float(message.hdg))
        ),
    )


@dataclass(frozen=True)
class AdsbReport:
    """An ADSB_VEHICLE traffic report with usable coordinates, in SI units."""

    icao_address: int
    age_s: float
    """Time since the target was last heard (tslc), s."""
    latitude_rad: float
    longitude_rad: float
    altitude_msl_m: float
    velocity_north_m_s: float
    """0 when the report carries no valid velocity and course."""
    velocity_east_m_s: float


def decode_adsb_vehicle(message: Message) -> AdsbReport | None:
    """An ADSB_VEHICLE message to SI units; None when its coordinates are not valid."""
    if not message.flags & mavlink.ADSB_FLAGS_VALID_COORDS:
        return None
    north = east = 0.0
    moving = mavlink.ADSB_FLAGS_VALID_VELOCITY | mavlink.ADSB_FLAGS_VALID_HEADING
    if message.flags & moving == moving:
        speed = units.cm_s_to_m_s(message.hor_velocity)
        course = units.cdeg_to_rad(float(message.heading))
        north, east = speed * math.cos(course), speed * math.sin(course)
    return AdsbReport(
        icao_address=int(message.ICAO_address),
        age_s=float(message.tslc),
        latitude_rad=units.degE7_to_rad(message.lat),
        longitude_rad=units.degE7_to_rad(message.lon),
        altitude_msl_m=units.mm_to_m(message.altitude),
        velocity_north_m_s=north,
        velocity_east_m_s=east,
    )


_FIRMWARE_TYPES = {
    mavlink.FIRMWARE_VERSION_TYPE_DEV: "dev",
    mavlink.FIRMWARE_VERSION_TYPE_ALPHA: "alpha",
    mavlink.FIRMWARE_VERSION_TYPE_BETA: "beta",
    mavlink.FIRMWARE_VERSION_TYPE_RC: "rc",
    mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL: "official",
}


@dataclass(frozen=True)
class FirmwareVersion:
    """AUTOPILOT_VERSION.flight_sw_version: major.minor.patch and the release type."""

    major: int
    minor: int
    patch: int
    release_type: int
    """FIRMWARE_VERSION_TYPE (0 dev, 64 alpha, 128 beta, 192 rc, 255 official)."""

    def __str__(self) -> str:
        kind = _FIRMWARE_TYPES.get(self.release_type, f"type {self.release_type}")
        return f"{self.major}.{self.minor}.{self.patch} ({kind})"


def encode_flight_sw_version(version: FirmwareVersion) -> int:
    """The uint32 of AUTOPILOT_VERSION.flight_sw_version (one byte each, major first)."""
    return (
        (version.major & 0xFF) << 24
        | (version.minor & 0xFF) << 16
        | (version.patch & 0xFF) << 8
        | (version.release_type & 0xFF)
    )


def decode_flight_sw_version(value: int) -> FirmwareVersion:
    """The version packed in AUTOPILOT_VERSION.flight_sw_version."""
    return FirmwareVersion(
        (value >> 24) & 0xFF, (value >> 16) & 0xFF, (value >> 8) & 0xFF, value & 0xFF
    )

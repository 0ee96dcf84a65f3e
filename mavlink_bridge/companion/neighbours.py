"""Decoded MAVLink messages to the guidance node's observations (own state, neighbours).

Two neighbour sources:

- ``adsb``: ADSB_VEHICLE traffic reports relayed by the UAV's own autopilot (no
  communication between the UAVs). The ICAO address of agent i is ICAO_ADDRESS_BASE +
  i + 1 (see :mod:`mavlink_bridge.autopilot.adsb`); a real transponder's address is mapped through
  ``icao_to_agent``. The report's age (tslc) is subtracted from its arrival time.
- ``telemetry``: the neighbours' own GLOBAL_POSITION_INT on a shared MAVLink network
  (system id = agent + 1), timed by its arrival on this UAV's autopilot clock, since
  another autopilot's time_boot_ms is on its own clock.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.node import NeighbourReport, OwnState
from mavlink_bridge.autopilot.adsb import ICAO_ADDRESS_BASE
from mavlink_bridge.wire import units

NeighbourSource = Literal["adsb", "telemetry"]
NEIGHBOUR_SOURCES: tuple[NeighbourSource, ...] = ("adsb", "telemetry")
_ADSB_NEEDED = mavlink.ADSB_FLAGS_VALID_COORDS


def own_state_from_global_position(message: Message) -> OwnState:
    """GLOBAL_POSITION_INT of the own autopilot to an OwnState on its clock."""
    return OwnState(
        time_s=message.time_boot_ms / 1000.0,
        latitude_rad=units.degE7_to_rad(message.lat),
        longitude_rad=units.degE7_to_rad(message.lon),
        altitude_msl_m=units.mm_to_m(message.alt),
        velocity_north_m_s=message.vx / 100.0,
        velocity_east_m_s=message.vy / 100.0,
        heading_rad=_heading_rad(message),
    )


def _heading_rad(message: Message) -> float:
    if message.hdg != 65535:
        return math.radians(message.hdg / 100.0)
    # Heading unknown: the ground track is the next best thing.
    return math.atan2(message.vy, message.vx)


def neighbour_from_global_position(message: Message, now_s: float) -> NeighbourReport | None:
    """A neighbour's GLOBAL_POSITION_INT, received at ``now_s`` (own autopilot clock)."""
    agent = message.get_srcSystem() - 1
    if agent < 0:
        return None
    return NeighbourReport(
        agent=agent,
        time_s=now_s,
        latitude_rad=units.degE7_to_rad(message.lat),
        longitude_rad=units.degE7_to_rad(message.lon),
        altitude_msl_m=units.mm_to_m(message.alt),
        velocity_north_m_s=message.vx / 100.0,
        velocity_east_m_s=message.vy / 100.0,
    )


def neighbour_from_adsb(
    message: Message, now_s: float, icao_to_agent: Mapping[int, int] | None = None
) -> NeighbourReport | None:
    """An ADSB_VEHICLE report received at ``now_s`` (own autopilot clock); None if unusable."""
    if not message.flags & _ADSB_NEEDED:
        return None
    if icao_to_agent is not None:
        agent = icao_to_agent.get(message.ICAO_address)
        if agent is None:
            return None
    else:
        agent = message.ICAO_address - ICAO_ADDRESS_BASE - 1
        if not 0 <= agent < 255:
            return None
    north = east = 0.0
    if message.flags & mavlink.ADSB_FLAGS_VALID_VELOCITY and message.flags & (
        mavlink.ADSB_FLAGS_VALID_HEADING
    ):
        speed = message.hor_velocity / 100.0
        course = math.radians(message.heading / 100.0)
        north, east = speed * math.cos(course), speed * math.sin(course)
    return NeighbourReport(
        agent=agent,
        time_s=now_s - float(message.tslc),
        latitude_rad=units.degE7_to_rad(message.lat),
        longitude_rad=units.degE7_to_rad(message.lon),
        altitude_msl_m=units.mm_to_m(message.altitude),
        velocity_north_m_s=north,
        velocity_east_m_s=east,
    )

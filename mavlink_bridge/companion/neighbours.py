"""Decoded MAVLink messages to the guidance node's observations (own state, neighbours).

Two neighbour sources:

- ``adsb``: ADSB_VEHICLE traffic reports relayed by the UAV's own autopilot (no
  communication between the UAVs). The ICAO address of agent i is ICAO_ADDRESS_BASE +
  i + 1 (see :mod:`mavlink_bridge.wire.messages`); a real transponder's address is mapped through
  ``icao_to_agent``. The report's age (tslc) is subtracted from its arrival time.
- ``telemetry``: the neighbours' own GLOBAL_POSITION_INT on a shared MAVLink network
  (system id = agent + 1), timed by its arrival on this UAV's autopilot clock, since
  another autopilot's time_boot_ms is on its own clock.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.node import NeighbourReport, OwnState
from mavlink_bridge.wire.messages import (
    decode_adsb_vehicle,
    decode_global_position,
    system_id_of_icao,
)

NeighbourSource = Literal["adsb", "telemetry"]
NEIGHBOUR_SOURCES: tuple[NeighbourSource, ...] = ("adsb", "telemetry")


def own_state_from_global_position(message: Message) -> OwnState:
    """GLOBAL_POSITION_INT of the own autopilot to an OwnState on its clock."""
    fix = decode_global_position(message)
    return OwnState(
        time_s=fix.time_boot_s,
        latitude_rad=fix.latitude_rad,
        longitude_rad=fix.longitude_rad,
        altitude_msl_m=fix.altitude_msl_m,
        velocity_north_m_s=fix.velocity_north_m_s,
        velocity_east_m_s=fix.velocity_east_m_s,
        heading_rad=fix.heading_or_track_rad,
    )


def neighbour_from_global_position(message: Message, now_s: float) -> NeighbourReport | None:
    """A neighbour's GLOBAL_POSITION_INT, received at ``now_s`` (own autopilot clock)."""
    agent = message.get_srcSystem() - 1
    if agent < 0:
        return None
    fix = decode_global_position(message)
    return NeighbourReport(
        agent=agent,
        time_s=now_s,
        latitude_rad=fix.latitude_rad,
        longitude_rad=fix.longitude_rad,
        altitude_msl_m=fix.altitude_msl_m,
        velocity_north_m_s=fix.velocity_north_m_s,
        velocity_east_m_s=fix.velocity_east_m_s,
    )


def adsb_agent(message: Message, icao_to_agent: Mapping[int, int] | None = None) -> int | None:
    """The agent an ADSB_VEHICLE reports, read before the rest is decoded: None when the
    report is unusable (its coordinates not valid, or its address neither in the simulated
    block nor in ``icao_to_agent`` when that is given)."""
    if not message.flags & mavlink.ADSB_FLAGS_VALID_COORDS:
        return None
    address = int(message.ICAO_address)
    if icao_to_agent is not None:
        return icao_to_agent.get(address)
    system_id = system_id_of_icao(address)
    return None if system_id is None else system_id - 1


def neighbour_from_adsb(message: Message, now_s: float, agent: int) -> NeighbourReport | None:
    """The ADSB_VEHICLE report of ``agent`` (as :func:`adsb_agent` read it), received at
    ``now_s`` (own autopilot clock); None if unusable."""
    report = decode_adsb_vehicle(message)
    if report is None:
        return None
    return NeighbourReport(
        agent=agent,
        time_s=now_s - report.age_s,
        latitude_rad=report.latitude_rad,
        longitude_rad=report.longitude_rad,
        altitude_msl_m=report.altitude_msl_m,
        velocity_north_m_s=report.velocity_north_m_s,
        velocity_east_m_s=report.velocity_east_m_s,
    )

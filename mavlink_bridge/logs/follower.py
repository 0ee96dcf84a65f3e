"""What an autopilot link's .tlog says about its aircraft, read as the file grows.

``formation run`` follows the SITL endpoints' logs with :class:`TlogFollower` to show
progress and, at the end, to compute its metrics from the logs alone (as a report of a
real flight's log would). Only messages from the autopilot (component 1) are read.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.messages import decode_global_position

_STAMP = struct.Struct(">Q")


@dataclass(frozen=True)
class TrackPoint:
    """One GLOBAL_POSITION_INT."""

    time_s: float
    """Autopilot clock (time_boot_ms / 1000), s."""
    latitude_rad: float
    longitude_rad: float
    altitude_msl_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float
    heading_rad: float
    """Compass heading, rad."""


@dataclass
class AircraftLog:
    """Everything read so far from one link's log."""

    system_id: int
    track: list[TrackPoint] = field(default_factory=list)
    airspeed: list[tuple[float, float]] = field(default_factory=list)
    """(autopilot time s, airspeed m/s) of each VFR_HUD, timed by the latest track point."""
    failsafe: list[tuple[float, bool]] = field(default_factory=list)
    """(autopilot time s, True when the HEARTBEAT says MAV_STATE_CRITICAL)."""
    custom_modes: list[tuple[float, int]] = field(default_factory=list)
    """(autopilot time s, HEARTBEAT custom_mode)."""

    @property
    def latest_time_s(self) -> float | None:
        """Autopilot time of the latest track point."""
        return self.track[-1].time_s if self.track else None


class TlogFollower:
    """Reads complete records appended to a .tlog since the last call."""

    def __init__(self, path: Path, system_id: int) -> None:
        self.path = path
        self.log = AircraftLog(system_id)
        self._offset = 0
        self._buffer = b""
        self._parser = mavlink.MAVLink(None, 255, 0)

    def poll(self) -> AircraftLog:
        """Read what was appended; returns the log so far."""
        try:
            with self.path.open("rb") as f:
                f.seek(self._offset)
                chunk = f.read()
        except FileNotFoundError:
            return self.log
        self._offset += len(chunk)
        data = self._buffer + chunk
        i = 0
        while len(data) - i >= _STAMP.size + 3:
            start = i + _STAMP.size
            marker = data[start]
            if marker == 0xFD:
                length = 12 + data[start + 1] + (13 if data[start + 2] & 1 else 0)
            elif marker == 0xFE:
                length = 8 + data[start + 1]
            else:
                i += 1  # not a record boundary: resynchronise
                continue
            if start + length > len(data):
                break
            self._record(data[start : start + length])
            i = start + length
        self._buffer = data[i:]
        return self.log

    def _record(self, packet: bytes) -> None:
        try:
            message = self._parser.decode(bytearray(packet))
        except mavlink.MAVError:
            return
        if (
            message.get_srcSystem() != self.log.system_id
            or message.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1
        ):
            return
        kind = message.get_type()
        log = self.log
        if kind == "GLOBAL_POSITION_INT":
            fix = decode_global_position(message)
            log.track.append(
                TrackPoint(
                    fix.time_boot_s,
                    fix.latitude_rad,
                    fix.longitude_rad,
                    fix.altitude_msl_m,
                    fix.velocity_north_m_s,
                    fix.velocity_east_m_s,
                    fix.heading_or_track_rad,
                )
            )
        elif kind == "VFR_HUD" and log.track:
            log.airspeed.append((log.track[-1].time_s, float(message.airspeed)))
        elif kind == "HEARTBEAT" and log.track:
            t = log.track[-1].time_s
            log.failsafe.append((t, message.system_status == mavlink.MAV_STATE_CRITICAL))
            log.custom_modes.append((t, int(message.custom_mode)))

"""What an autopilot link's .tlog says about its aircraft so far, read as the file grows.

``formation run`` follows the SITL endpoints' logs with :class:`TlogFollower` to show
progress (and to see convergence). Its metrics are not computed from this: they come
from the complete logs, decoded by :mod:`mavlink_bridge.logs.flight_log` as
``formation report`` decodes them. Records are read by
:class:`~mavlink_bridge.wire.tlog.TlogTail` (the checks :func:`~mavlink_bridge.wire.tlog.scan_tlog`
makes) and GLOBAL_POSITION_INT by :func:`~mavlink_bridge.wire.messages.decode_global_position`.
Only messages from the aircraft's autopilot (component 1) are read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.codec import decode_packet
from mavlink_bridge.wire.messages import decode_global_position
from mavlink_bridge.wire.tlog import TlogTail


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
    """Compass heading (the ground track when the autopilot does not know it), rad."""


@dataclass
class LiveAircraft:
    """Everything read so far from one link's log."""

    system_id: int
    track: list[TrackPoint] = field(default_factory=list)
    failsafe: list[tuple[float, bool]] = field(default_factory=list)
    """(autopilot time s of the latest track point, True when the HEARTBEAT says
    MAV_STATE_CRITICAL) of each HEARTBEAT."""
    custom_modes: list[tuple[float, int]] = field(default_factory=list)
    """(autopilot time s of the latest track point, HEARTBEAT custom_mode)."""

    @property
    def latest_time_s(self) -> float | None:
        """Autopilot time of the latest track point."""
        return self.track[-1].time_s if self.track else None


class TlogFollower:
    """Reads the records appended to one link's .tlog since the last call."""

    def __init__(self, path: Path, system_id: int) -> None:
        self.path = path
        self.log = LiveAircraft(system_id)
        self._tail = TlogTail(path)
        self._parser = mavlink.MAVLink(None, 255, 0)

    def poll(self) -> LiveAircraft:
        """Read what was appended; returns the aircraft so far."""
        for record in self._tail.read():
            try:
                message = decode_packet(self._parser, record.packet)
            except mavlink.MAVError:
                continue  # framing and CRC held: an odd payload, as flight_log skips it
            if (
                message.get_srcSystem() == self.log.system_id
                and message.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
            ):
                self._message(message)
        return self.log

    def _message(self, message: mavlink.MAVLink_message) -> None:
        kind = message.get_msgId()
        log = self.log
        if kind == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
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
        elif kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT and log.track:
            t = log.track[-1].time_s
            log.failsafe.append((t, message.system_status == mavlink.MAV_STATE_CRITICAL))
            log.custom_modes.append((t, int(message.custom_mode)))

"""Telemetry stream scheduling in simulated time (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM)."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

DEFAULT_STREAM_RATE_HZ = 0.0
"""Rate of each stream before a client asks: like ArduPlane SITL, nothing but HEARTBEAT."""
DEFAULT_MESSAGE_RATE_HZ = 4.0
"""Rate for SET_MESSAGE_INTERVAL with interval 0 ("the default rate")."""
MAX_STREAM_RATE_HZ = 400.0
_MAX_CATCH_UP = 10

STREAMABLE_MESSAGE_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_VFR_HUD,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    }
)
"""Messages a client may ask for by SET_MESSAGE_INTERVAL (HEARTBEAT's rate too)."""

TELEMETRY_MESSAGE_IDS = STREAMABLE_MESSAGE_IDS - {mavlink.MAVLINK_MSG_ID_HEARTBEAT}

DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    mavlink.MAV_DATA_STREAM_POSITION: (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    mavlink.MAV_DATA_STREAM_EXTRA1: (
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    ),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    ),
}
"""REQUEST_DATA_STREAM groups, following ArduPilot's assignment of messages to groups."""
DATA_STREAM_GROUPS[mavlink.MAV_DATA_STREAM_ALL] = tuple(
    sorted({m for group in DATA_STREAM_GROUPS.values() for m in group})
)


class StreamScheduler:
    """Per-message rates and next due times, in simulated seconds."""

    def __init__(self, now_s: float) -> None:
        self._interval_s: dict[int, float] = {}
        self._next_s: dict[int, float] = {}
        self._start_s = now_s

    def set_rate(self, message_id: int, rate_hz: float, now_s: float) -> None:
        """Stream ``message_id`` at ``rate_hz`` (0 stops it); the first one goes out now."""
        if not math.isfinite(rate_hz) or rate_hz <= 0:
            self._interval_s.pop(message_id, None)
            self._next_s.pop(message_id, None)
            return
        self._interval_s[message_id] = 1.0 / min(rate_hz, MAX_STREAM_RATE_HZ)
        self._next_s[message_id] = now_s

    def rate_hz(self, message_id: int) -> float:
        """Current rate of a message, Hz (0 when not streamed)."""
        interval = self._interval_s.get(message_id)
        return 0.0 if interval is None else 1.0 / interval

    def due(self, now_s: float) -> list[int]:
        """Message ids to send at ``now_s``, one entry per slot that came due."""
        out: list[int] = []
        for message_id, next_s in self._next_s.items():
            if next_s > now_s:
                continue
            interval = self._interval_s[message_id]
            count = 0
            while next_s <= now_s and count < _MAX_CATCH_UP:
                out.append(message_id)
                next_s += interval
                count += 1
            if next_s <= now_s:
                next_s = now_s + interval  # fell far behind: do not burst
            self._next_s[message_id] = next_s
        return out

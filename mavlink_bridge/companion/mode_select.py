"""A ground station's selection of the steering mode on several vehicles, sans-I/O.

A guidance node never takes the steering mode back by itself once an autopilot has left
it (a pilot's change, a reboot): a pilot selects it again, and the node resumes. When the
autopilot is a simulator that ``formation run`` started and restarted itself, the run is
that pilot: :class:`ModeSelector` sends each vehicle the DO_SET_MODE the node's profile
engages (:func:`~mavlink_bridge.companion.profiles.set_mode_command`: GUIDED, or OFFBOARD)
from a ground station's ids, until each has answered ACCEPTED, and is fed the replies.
It never reads a clock and never touches a socket.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.companion.profiles import ProfileName, set_mode_command
from mavlink_bridge.wire.framing import decode_datagram
from mavlink_bridge.wire.signing import SigningConfig

logger = logging.getLogger(__name__)

GCS_SYSTEM_ID = 255
"""The system id a ground station uses (MAVProxy, QGroundControl)."""
RETRY_S = 1.0
"""Time between DO_SET_MODE attempts to a vehicle that has not accepted, s."""


class ModeSelector:
    """DO_SET_MODE of a profile's steering mode to each vehicle until it is accepted."""

    def __init__(
        self,
        system_ids: Iterable[int],
        profile: ProfileName,
        signing: SigningConfig | None = None,
        retry_s: float = RETRY_S,
    ) -> None:
        """``signing``: sign the commands (an autopilot with signing on refuses unsigned)."""
        self.profile = profile
        self.pending = set(system_ids)
        """Vehicles that have not accepted yet."""
        self.refused: dict[int, int] = {}
        """By vehicle, DO_SET_MODE answers other than ACCEPTED."""
        self.sent = 0
        self._retry_s = retry_s
        self._next_s: dict[int, float] = {}
        self._encoder = mavlink.MAVLink(None, GCS_SYSTEM_ID, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        if signing is not None:
            self._encoder.signing.secret_key = signing.key
            self._encoder.signing.link_id = signing.link_id
            self._encoder.signing.timestamp = signing.initial_timestamp
            self._encoder.signing.sign_outgoing = True
        self._parser = mavlink.MAVLink(None, GCS_SYSTEM_ID, mavlink.MAV_COMP_ID_MISSIONPLANNER)

    @property
    def done(self) -> bool:
        """Every vehicle has accepted."""
        return not self.pending

    def poll(self, now_s: float) -> list[bytes]:
        """The commands due at ``now_s`` (any clock, the caller's), one packet each."""
        out: list[bytes] = []
        for system_id in sorted(self.pending):
            if now_s < self._next_s.get(system_id, -float("inf")):
                continue
            message = set_mode_command(self._encoder, system_id, self.profile)
            out.append(bytes(message.pack(self._encoder)))
            self._encoder.seq = (self._encoder.seq + 1) % 256
            self._next_s[system_id] = now_s + self._retry_s
            self.sent += 1
        return out

    def receive(self, data: bytes) -> None:
        """A datagram from the vehicles (their ACKs; everything else is ignored)."""
        for message in decode_datagram(self._parser, data).messages:
            if (
                message.get_type() != "COMMAND_ACK"
                or message.command != mavlink.MAV_CMD_DO_SET_MODE
                or message.get_srcSystem() not in self.pending
            ):
                continue
            system_id = message.get_srcSystem()
            if message.result == mavlink.MAV_RESULT_ACCEPTED:
                self.pending.discard(system_id)
                logger.info("sysid %d: steering mode selected", system_id)
            else:
                self.refused[system_id] = self.refused.get(system_id, 0) + 1

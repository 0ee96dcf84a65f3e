"""MAVLink 2 signing: the key file, and verification of incoming packets.

Verification is done here rather than by pymavlink's ``check_signature``, which records a
stream's timestamp before comparing the signature, so one forged packet with a large
timestamp would make every later genuine packet of that stream look like a replay.
"""

from __future__ import annotations

import hashlib
import logging
import struct
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from mavlink_bridge.errors import MavlinkBridgeError

logger = logging.getLogger(__name__)

KEY_LENGTH_BYTES = 32
SIGNATURE_BLOCK_BYTES = 13
SIGNING_EPOCH_UNIX_S = 1_420_070_400.0
"""2015-01-01T00:00:00Z: the origin of MAVLink signing timestamps (10 us units)."""
_NEW_STREAM_TOLERANCE = 6_000_000
"""A new stream may start up to one minute (in 10 us units) behind our timestamp."""
UNSIGNED_ALLOWED_MESSAGE_IDS = frozenset({109, 166})
"""RADIO_STATUS and RADIO: what ArduPilot accepts unsigned when signing is on."""


class SigningKeyError(MavlinkBridgeError, ValueError):
    """A signing key file is missing, unreadable or not a valid key."""


def load_key(path: Path) -> bytes:
    """Read a 32-byte signing key.

    The file holds either the 32 raw bytes, 64 hexadecimal characters, or a passphrase
    (one line of text), from which the key is sha256(passphrase) as MAVProxy derives it.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{path}: cannot read signing key: {exc}") from exc
    if len(raw) == KEY_LENGTH_BYTES:
        return raw
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError as exc:
        raise SigningKeyError(f"{path}: neither 32 raw bytes nor text") from exc
    if not text:
        raise SigningKeyError(f"{path}: empty signing key file")
    if len(text) == 2 * KEY_LENGTH_BYTES:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


def unix_to_signing_timestamp(unix_s: float) -> int:
    """Unix time (s) to a signing timestamp (10 us units since 2015-01-01)."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def current_signing_timestamp() -> int:
    """Signing timestamp of the wall clock now (used only at construction by callers)."""
    return unix_to_signing_timestamp(time.time())


@dataclass(frozen=True)
class SigningConfig:
    """Signing settings of one endpoint."""

    key: bytes
    """The 32-byte secret key."""
    link_id: int = 0
    """Link id put in our outgoing signatures."""
    initial_timestamp: int = 0
    """Our first signing timestamp (10 us since 2015); pass current_signing_timestamp()."""

    def __post_init__(self) -> None:
        if len(self.key) != KEY_LENGTH_BYTES:
            raise SigningKeyError(
                f"signing key must be {KEY_LENGTH_BYTES} bytes, got {len(self.key)}"
            )
        if not 0 <= self.link_id <= 255:
            raise SigningKeyError(f"link_id must be 0..255, got {self.link_id}")


def is_signed(packet: bytes) -> bool:
    """True when ``packet`` is a MAVLink 2 packet that carries a signature block."""
    return (
        len(packet) >= 10 + 2 + SIGNATURE_BLOCK_BYTES
        and packet[0] == 0xFD
        and bool(packet[2] & 0x01)
    )


def signed_with(key: bytes, packet: bytes) -> bool:
    """True when a signed packet's signature was made with ``key`` (its timestamp is not
    checked: see :meth:`SignatureVerifier.verify`)."""
    return hashlib.sha256(key + packet[:-6]).digest()[:6] == packet[-6:]


class SignatureProblem(Enum):
    """Why a packet failed verification (what a user must change differs)."""

    UNSIGNED = "unsigned"
    """No signature, while signing is on."""
    OTHER_KEY = "other_key"
    """Signed with another key."""
    STALE = "stale"
    """Signed with our key but replayed or too old (its timestamp)."""


def signature_problem(key: bytes, packet: bytes) -> SignatureProblem | None:
    """Why ``packet`` would fail verification with ``key``; None when its signature is
    made with ``key`` and only the (stateful) timestamp check can tell."""
    if not is_signed(packet):
        return SignatureProblem.UNSIGNED
    if not signed_with(key, packet):
        return SignatureProblem.OTHER_KEY
    return None


class SignatureVerifier:
    """Checks signatures and per-stream timestamps of incoming MAVLink 2 packets."""

    def __init__(self, config: SigningConfig) -> None:
        self._key = config.key
        self._stream_timestamps: dict[tuple[int, int, int], int] = {}
        self.timestamp = config.initial_timestamp
        """Highest timestamp seen or used (10 us units); the encoder's is kept at least this."""

    def verify(self, packet: bytes) -> bool:
        """True when a signed MAVLink 2 packet carries a valid, fresh signature."""
        if not is_signed(packet) or not signed_with(self._key, packet):
            return False
        link_id = packet[-13]
        timestamp_low, timestamp_high = struct.unpack("<IH", packet[-12:-6])
        timestamp = timestamp_low | (timestamp_high << 32)
        stream = (link_id, packet[5], packet[6])
        last = self._stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            logger.debug("replayed or stale signature on stream %s", stream)
            return False
        if last is None and timestamp + _NEW_STREAM_TOLERANCE < self.timestamp:
            logger.debug("new signed stream %s too far in the past", stream)
            return False
        self._stream_timestamps[stream] = timestamp
        self.timestamp = max(self.timestamp, timestamp)
        return True

"""Telemetry logs (.tlog): each packet preceded by its 8-byte big-endian time in us.

This is the format MAVProxy and QGroundControl write and pymavlink's ``mavlogdump.py``
reads. The writer buffers and flushes on demand; the SITL runner flushes at least once a
second of wall time, so a crash loses at most the last second.

Reading comes in two strengths. :func:`read_tlog` is strict by default: it yields records
until the first one that does not hold and then raises :class:`TlogFormatError` naming the
file and the byte offset. :func:`scan_tlog` is tolerant: it keeps every record that holds
(framing, CRC and a plausible timestamp), and reports each unreadable span
(:class:`TlogDamage`) after resynchronising on the next plausible timestamp + start marker
whose packet passes its CRC. A log cut short by a crash, or with a few flipped bits,
therefore keeps everything but the damaged records.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

from pymavlink.dialects.v20 import ardupilotmega as mavlink

logger = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")
_V1_MARKER = 0xFE
_V2_MARKER = 0xFD
_IFLAG_SIGNED = 0x01
_SIGNATURE_LEN = 13
_MIN_RECORD_LEN = _STAMP.size + 3

PLAUSIBLE_UNIX_TIME_US = (946_684_800_000_000, 4_102_444_800_000_000)
"""Timestamps a record may carry (2000-01-01 to 2100-01-01, Unix us); others are damage."""
MAX_BACKWARD_STEP_US = 3_600_000_000
"""Largest step back in time between consecutive records before the later one is suspect."""
MAX_FORWARD_STEP_US = 86_400_000_000
"""Largest step forward in time between consecutive records before the later one is
suspect (a day: logs of a ground station left running across a pause stay readable)."""


class TlogFormatError(ValueError):
    """A .tlog file ends inside a record or a record is not a MAVLink packet.

    ``path`` and ``offset_bytes`` (of the first byte that could not be read, counted from
    the start of the file) are kept as attributes and named in the message.
    """

    def __init__(self, path: Path, offset_bytes: int, reason: str) -> None:
        super().__init__(f"{path}: byte {offset_bytes}: {reason}")
        self.path = path
        self.offset_bytes = offset_bytes
        self.reason = reason


@dataclass(frozen=True)
class TlogRecord:
    """One record of a .tlog."""

    timestamp_us: int
    """Unix time at which the logger saw the packet, us."""
    offset_bytes: int
    """Position of the record (its timestamp) in the file, bytes."""
    packet: bytes
    """The MAVLink packet, start marker to checksum (and signature)."""


@dataclass(frozen=True)
class TlogDamage:
    """A span of a .tlog that holds no readable record."""

    path: Path
    """The file."""
    offset_bytes: int
    """First byte of the span, from the start of the file."""
    length_bytes: int
    """Bytes skipped before the next readable record (or the end of the file)."""
    reason: str
    """Why the record at ``offset_bytes`` could not be read."""

    def __str__(self) -> str:
        return (
            f"{self.path}: byte {self.offset_bytes}: {self.reason} "
            f"({self.length_bytes} bytes skipped)"
        )

    def error(self) -> TlogFormatError:
        """The strict reader's exception for this span."""
        return TlogFormatError(self.path, self.offset_bytes, self.reason)


@dataclass(frozen=True)
class TlogScan:
    """Everything readable in one .tlog, and what was not."""

    path: Path
    """The file."""
    size_bytes: int
    """Length of the file, bytes."""
    records: tuple[TlogRecord, ...]
    """Records that hold, in file order."""
    damage: tuple[TlogDamage, ...]
    """Unreadable spans, in file order; empty for an intact log."""

    @property
    def intact(self) -> bool:
        """True when every byte of the file belongs to a readable record."""
        return not self.damage

    @property
    def damaged_bytes(self) -> int:
        """Bytes in unreadable spans."""
        return sum(d.length_bytes for d in self.damage)


class TlogWriter:
    """Appends timestamped packets to a .tlog file."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: BinaryIO = path.open("ab")
        self.records_written = 0

    def write(self, timestamp_us: int, packet: bytes) -> None:
        """Log one MAVLink packet with its Unix time in microseconds."""
        self._file.write(_STAMP.pack(timestamp_us))
        self._file.write(packet)
        self.records_written += 1

    def flush(self) -> None:
        """Push buffered records to the operating system."""
        self._file.flush()

    def close(self) -> None:
        """Flush and close."""
        if not self._file.closed:
            self._file.flush()
            self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def _check_record(
    data: bytes, offset: int, previous_us: int | None, resynchronising: bool
) -> tuple[int, int] | str:
    """(timestamp_us, record length) of the record at ``offset``, or why it does not hold.

    While resynchronising, a packet of an id the dialect does not know is refused too: its
    CRC cannot be checked, so it is no evidence of a record boundary.
    """
    n = len(data)
    if n - offset < _MIN_RECORD_LEN:
        return f"truncated record ({n - offset} bytes left)"
    (timestamp_us,) = _STAMP.unpack_from(data, offset)
    start = offset + _STAMP.size
    marker = data[start]
    if marker == _V2_MARKER:
        flags = data[start + 2]
        if flags & ~_IFLAG_SIGNED:
            return f"unknown MAVLink 2 incompatibility flags 0x{flags:02x}"
        signature = _SIGNATURE_LEN if flags & _IFLAG_SIGNED else 0
        header = 10
        if n - start < header:
            return "truncated packet header"
        message_id = data[start + 7] | (data[start + 8] << 8) | (data[start + 9] << 16)
    elif marker == _V1_MARKER:
        signature = 0
        header = 6
        if n - start < header:
            return "truncated packet header"
        message_id = data[start + 5]
    else:
        return f"no MAVLink start marker after the timestamp (found 0x{marker:02x})"
    payload = data[start + 1]
    length = header + payload + 2 + signature
    if start + length > n:
        return f"truncated packet ({n - start} of {length} bytes)"
    low, high = PLAUSIBLE_UNIX_TIME_US
    if not low <= timestamp_us <= high:
        return f"implausible timestamp {timestamp_us} us"
    if previous_us is not None and not (
        previous_us - MAX_BACKWARD_STEP_US <= timestamp_us <= previous_us + MAX_FORWARD_STEP_US
    ):
        return f"timestamp jumps by {(timestamp_us - previous_us) / 1e6:.6g} s"
    spec = mavlink.mavlink_map.get(message_id)
    if spec is None:
        if resynchronising:
            return f"unknown message id {message_id}"
        return (timestamp_us, _STAMP.size + length)
    crc_end = start + header + payload
    crc = mavlink.x25crc(data[start + 1 : crc_end])
    crc.accumulate(bytes([spec.crc_extra]))
    if crc.crc != (data[crc_end] | (data[crc_end + 1] << 8)):
        return f"bad CRC in message id {message_id}"
    return (timestamp_us, _STAMP.size + length)


def _resynchronise(data: bytes, offset: int, previous_us: int | None) -> int:
    """Offset of the next plausible record after ``offset`` (len(data) if none)."""
    n = len(data)
    search = offset + _STAMP.size + 1
    while True:
        v2 = data.find(bytes([_V2_MARKER]), search)
        v1 = data.find(bytes([_V1_MARKER]), search)
        found = [m for m in (v1, v2) if m >= 0]
        if not found:
            return n
        marker = min(found)
        candidate = marker - _STAMP.size
        if not isinstance(_check_record(data, candidate, previous_us, True), str):
            return candidate
        search = marker + 1


def _scan(data: bytes, path: Path) -> Iterator[TlogRecord | TlogDamage]:
    offset = 0
    previous_us: int | None = None
    n = len(data)
    while offset < n:
        checked = _check_record(data, offset, previous_us, False)
        if isinstance(checked, str):
            resume = _resynchronise(data, offset, previous_us)
            yield TlogDamage(path, offset, resume - offset, checked)
            offset = resume
            continue
        timestamp_us, length = checked
        yield TlogRecord(timestamp_us, offset, data[offset + _STAMP.size : offset + length])
        previous_us = timestamp_us
        offset += length


def scan_tlog(path: Path) -> TlogScan:
    """Read every readable record of a .tlog and report the unreadable spans.

    Never raises for content (an unreadable file is an ``OSError``); each damaged span is
    logged as a warning naming the file and the byte offset.
    """
    data = path.read_bytes()
    records: list[TlogRecord] = []
    damage: list[TlogDamage] = []
    for item in _scan(data, path):
        if isinstance(item, TlogDamage):
            logger.warning("%s", item)
            damage.append(item)
        else:
            records.append(item)
    return TlogScan(path, len(data), tuple(records), tuple(damage))


def read_tlog(path: Path, strict: bool = True) -> Iterator[tuple[int, bytes]]:
    """Yield (timestamp_us, packet bytes) of every record of a .tlog file.

    ``strict``: raise :class:`TlogFormatError` (file and byte offset) at the first record
    that does not hold, after yielding the ones before it. Otherwise skip damaged spans,
    logging each as a warning, and carry on with the next readable record.
    """
    for item in _scan(path.read_bytes(), path):
        if isinstance(item, TlogDamage):
            if strict:
                raise item.error()
            logger.warning("%s", item)
            continue
        yield item.timestamp_us, item.packet

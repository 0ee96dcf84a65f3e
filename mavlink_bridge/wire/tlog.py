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
therefore keeps everything but the damaged records. :class:`TlogTail` reads a log that
is still being written, record by record as it grows, with the same record checks.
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

from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire.codec import frame_crc, stored_crc

logger = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")
_V1_MARKER = 0xFE
_V2_MARKER = 0xFD
_IFLAG_SIGNED = 0x01
_SIGNATURE_LEN = 13
_MIN_RECORD_LEN = _STAMP.size + 3
_MAX_RECORD_LEN = _STAMP.size + 10 + 255 + 2 + _SIGNATURE_LEN

PLAUSIBLE_UNIX_TIME_US = (946_684_800_000_000, 4_102_444_800_000_000)
"""Timestamps a record may carry (2000-01-01 to 2100-01-01, Unix us); others are damage."""
MAX_TIMESTAMP_SPIKE_US = 60_000_000
"""A record whose time is this far from the median of its neighbours' (two either side)
has a corrupted timestamp: it is damage even though its packet holds. Steps (a ground
station paused, a clock set) move the median with them and are kept."""
RESYNC_WINDOW_US = (-3_600_000_000, 86_400_000_000)
"""While resynchronising, a candidate record's time must lie this close (back, forward)
to the recent records' median: bytes of a packet that happen to frame as a record rarely
do."""
_NEIGHBOURS = 2


class TlogFormatError(MavlinkBridgeError, ValueError):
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


def _check_record(data: bytes, offset: int, recent_us: int | None) -> tuple[int, int] | str:
    """(timestamp_us, record length) of the record at ``offset``, or why it does not hold.

    ``recent_us``: the median time of the last records read, given while resynchronising.
    Then a packet of an id the dialect does not know is refused too: its CRC cannot be
    checked, so it is no evidence of a record boundary.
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
    if recent_us is not None and not (
        RESYNC_WINDOW_US[0] <= timestamp_us - recent_us <= RESYNC_WINDOW_US[1]
    ):
        return f"timestamp {(timestamp_us - recent_us) / 1e6:.6g} s from the records before"
    spec = mavlink.mavlink_map.get(message_id)
    if spec is None:
        if recent_us is not None:
            return f"unknown message id {message_id}"
        return (timestamp_us, _STAMP.size + length)
    crc_end = start + header + payload
    if frame_crc(data, start, crc_end, bytes((spec.crc_extra,))) != stored_crc(data, crc_end):
        return f"bad CRC in message id {message_id}"
    return (timestamp_us, _STAMP.size + length)


def _resynchronise(data: bytes, offset: int, recent_us: int | None) -> int:
    """Offset of the next plausible record after ``offset`` (len(data) if none)."""
    n = len(data)
    search = offset + _STAMP.size + 1
    reference = recent_us if recent_us is not None else PLAUSIBLE_UNIX_TIME_US[0]
    while True:
        v2 = data.find(bytes([_V2_MARKER]), search)
        v1 = data.find(bytes([_V1_MARKER]), search)
        found = [m for m in (v1, v2) if m >= 0]
        if not found:
            return n
        marker = min(found)
        candidate = marker - _STAMP.size
        if recent_us is None:
            # Nothing read yet: only the absolute window and the CRC vouch for it.
            checked = _check_record(data, candidate, None)
            plausible = not isinstance(checked, str) and (
                mavlink.mavlink_map.get(_message_id(data, candidate)) is not None
            )
        else:
            plausible = not isinstance(_check_record(data, candidate, reference), str)
        if plausible:
            return candidate
        search = marker + 1


def _message_id(data: bytes, offset: int) -> int:
    start = offset + _STAMP.size
    if data[start] == _V2_MARKER:
        return data[start + 7] | (data[start + 8] << 8) | (data[start + 9] << 16)
    return data[start + 5]


def _median(values: list[int]) -> int:
    ordered = sorted(values)
    return ordered[len(ordered) // 2]


def _framed(data: bytes, path: Path) -> tuple[list[TlogRecord], list[TlogDamage]]:
    """Records whose framing and CRC hold, and the spans between them that do not."""
    records: list[TlogRecord] = []
    damage: list[TlogDamage] = []
    offset = 0
    n = len(data)
    while offset < n:
        checked = _check_record(data, offset, None)
        if isinstance(checked, str):
            recent = [r.timestamp_us for r in records[-2 * _NEIGHBOURS - 1 :]]
            resume = _resynchronise(data, offset, _median(recent) if recent else None)
            damage.append(TlogDamage(path, offset, resume - offset, checked))
            offset = resume
            continue
        timestamp_us, length = checked
        records.append(
            TlogRecord(timestamp_us, offset, data[offset + _STAMP.size : offset + length])
        )
        offset += length
    return records, damage


def _timestamp_spikes(
    records: list[TlogRecord], path: Path
) -> tuple[list[TlogRecord], list[TlogDamage]]:
    """Split off records whose time is far from their neighbours' median."""
    kept: list[TlogRecord] = []
    damage: list[TlogDamage] = []
    stamps = [r.timestamp_us for r in records]
    for k, record in enumerate(records):
        window = stamps[max(0, k - _NEIGHBOURS) : k + _NEIGHBOURS + 1]
        step_us = record.timestamp_us - _median(window)
        if len(window) >= 3 and abs(step_us) > MAX_TIMESTAMP_SPIKE_US:
            damage.append(
                TlogDamage(
                    path,
                    record.offset_bytes,
                    _STAMP.size + len(record.packet),
                    f"timestamp {step_us / 1e6:.6g} s out of step with its neighbours",
                )
            )
        else:
            kept.append(record)
    return kept, damage


def _scan(data: bytes, path: Path) -> TlogScan:
    records, damage = _framed(data, path)
    records, spikes = _timestamp_spikes(records, path)
    damage = sorted(damage + spikes, key=lambda d: d.offset_bytes)
    return TlogScan(path, len(data), tuple(records), tuple(damage))


def scan_tlog(path: Path) -> TlogScan:
    """Read every readable record of a .tlog and report the unreadable spans.

    Never raises for content (an unreadable file is an ``OSError``); each damaged span is
    logged as a warning naming the file and the byte offset.
    """
    scan = _scan(path.read_bytes(), path)
    for damage in scan.damage:
        logger.warning("%s", damage)
    return scan


def _runs_past_end(data: bytes, offset: int) -> bool:
    """Whether the record at ``offset`` may be whole once more bytes arrive: the data ends
    before its timestamp and header, or before the length its header gives."""
    n = len(data)
    start = offset + _STAMP.size
    if n - offset < _MIN_RECORD_LEN:
        return True
    marker = data[start]
    if marker == _V2_MARKER:
        header = 10
        signature = _SIGNATURE_LEN if data[start + 2] & _IFLAG_SIGNED else 0
    elif marker == _V1_MARKER:
        header, signature = 6, 0
    else:
        return False
    return start + header + data[start + 1] + 2 + signature > n


class TlogTail:
    """The records appended to a .tlog since the last :meth:`read`: a live log, followed.

    Each record is checked as :func:`scan_tlog` checks it (framing, CRC, a plausible
    timestamp). A record the file ends inside is read once it is whole; a span that holds
    no record is skipped by resynchronising as :func:`scan_tlog` does, and kept in
    :attr:`damage`. Timestamp spikes are not looked for (that needs the records after
    each one): a follower that must not miss them reads the whole file with
    :func:`scan_tlog` once it is complete.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.damage: list[TlogDamage] = []
        """Unreadable spans met so far, in file order."""
        self._base = 0
        """File offset of the first byte of ``_pending``."""
        self._pending = b""
        self._recent_us: list[int] = []

    def read(self) -> list[TlogRecord]:
        """The whole records appended since the last call (none while the file is absent)."""
        try:
            with self.path.open("rb") as f:
                f.seek(self._base + len(self._pending))
                chunk = f.read()
        except FileNotFoundError:
            return []
        data = self._pending + chunk
        records: list[TlogRecord] = []
        offset = 0
        while offset < len(data):
            if _runs_past_end(data, offset):
                break
            checked = _check_record(data, offset, None)
            if isinstance(checked, str):
                recent = _median(self._recent_us) if self._recent_us else None
                resume = _resynchronise(data, offset, recent)
                if resume == len(data):
                    if len(data) - offset <= 2 * _MAX_RECORD_LEN:
                        break  # the next record may be the one still being written
                    resume = len(data) - _MAX_RECORD_LEN
                self.damage.append(
                    TlogDamage(self.path, self._base + offset, resume - offset, checked)
                )
                offset = resume
                continue
            timestamp_us, length = checked
            packet = data[offset + _STAMP.size : offset + length]
            records.append(TlogRecord(timestamp_us, self._base + offset, packet))
            self._recent_us = [*self._recent_us[-2 * _NEIGHBOURS :], timestamp_us]
            offset += length
        self._base += offset
        self._pending = data[offset:]
        return records


def read_tlog(path: Path, strict: bool = True) -> Iterator[tuple[int, bytes]]:
    """Yield (timestamp_us, packet bytes) of every record of a .tlog file.

    ``strict``: raise :class:`TlogFormatError` (file and byte offset) at the first record
    that does not hold, after yielding the ones before it. Otherwise skip damaged spans,
    logging each as a warning, and carry on with the next readable record.
    """
    scan = _scan(path.read_bytes(), path)
    first_bad = scan.damage[0].offset_bytes if scan.damage else scan.size_bytes
    for record in scan.records:
        if strict and record.offset_bytes >= first_bad:
            break
        yield record.timestamp_us, record.packet
    if scan.damage:
        if strict:
            raise scan.damage[0].error()
        for damage in scan.damage:
            logger.warning("%s", damage)

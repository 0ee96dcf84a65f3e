"""Telemetry logs (.tlog): each packet preceded by its 8-byte big-endian time in us.

This is the format MAVProxy and QGroundControl write and pymavlink's ``mavlogdump.py``
reads. The writer buffers and flushes on demand; the SITL runner flushes at least once a
second of wall time, so a crash loses at most the last second.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

logger = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")


class TlogFormatError(ValueError):
    """A .tlog file ends inside a record or a record is not a MAVLink packet."""


def _packet_length(data: bytes, offset: int) -> int:
    marker = data[offset]
    if marker == 0xFD:
        signed = data[offset + 2] & 0x01
        return 10 + data[offset + 1] + 2 + (13 if signed else 0)
    if marker == 0xFE:
        return 6 + data[offset + 1] + 2
    raise TlogFormatError(f"no MAVLink start marker at byte {offset} (found 0x{marker:02x})")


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


def read_tlog(path: Path) -> Iterator[tuple[int, bytes]]:
    """Yield (timestamp_us, packet bytes) of every record of a .tlog file."""
    data = path.read_bytes()
    offset = 0
    while offset < len(data):
        if len(data) - offset < _STAMP.size + 3:
            raise TlogFormatError(f"{path}: truncated record at byte {offset}")
        (timestamp_us,) = _STAMP.unpack_from(data, offset)
        start = offset + _STAMP.size
        length = _packet_length(data, start)
        if start + length > len(data):
            raise TlogFormatError(f"{path}: truncated packet at byte {start}")
        yield timestamp_us, data[start : start + length]
        offset = start + length

"""Tolerant .tlog reading over the recorded flight in tests/data/j3cub-flight/.

Each damaged copy is made in tmp_path from a golden log; the assertions count what is
recovered against the golden records, so a reader that loses more (or invents records)
fails.
"""

from __future__ import annotations

import logging
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.tlog import TlogFormatError, TlogRecord, read_tlog, scan_tlog

DATA = Path(__file__).resolve().parents[1] / "data" / "j3cub-flight"
GOLDEN = sorted(DATA.glob("sysid*.tlog"))
STAMP_LEN = 8
GOLDEN_RECORDS = scan_tlog(GOLDEN[0]).records


def _message_id(packet: bytes) -> int:
    return packet[7] | (packet[8] << 8) | (packet[9] << 16)


def _records(path: Path) -> tuple[TlogRecord, ...]:
    scan = scan_tlog(path)
    assert scan.intact, scan.damage
    return scan.records


def _mavlogdump_count(path: Path) -> int:
    dump = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    lines = [line for line in dump.stdout.splitlines() if line.strip()]
    assert not any("BAD_DATA" in line or "UNKNOWN" in line for line in lines)
    return len(lines)


def test_golden_logs_exist_and_are_small() -> None:
    assert [p.name for p in GOLDEN] == [f"sysid{k}.tlog" for k in range(1, 7)]
    total = sum(p.stat().st_size for p in DATA.parent.rglob("*") if p.is_file())
    assert total < 2_000_000


@pytest.mark.parametrize("path", GOLDEN, ids=[p.name for p in GOLDEN])
def test_golden_log_reads_whole_and_as_mavlogdump_does(path: Path) -> None:
    # One link's log of the recorded flight: every byte is in a record, the strict reader
    # agrees, and pymavlink's own reader sees the same number of messages.
    scan = scan_tlog(path)
    assert scan.intact
    assert sum(STAMP_LEN + len(r.packet) for r in scan.records) == scan.size_bytes
    assert [(r.timestamp_us, r.packet) for r in scan.records] == list(read_tlog(path))
    assert len(scan.records) > 1000
    assert _mavlogdump_count(path) == len(scan.records)


@pytest.fixture
def golden(tmp_path: Path) -> tuple[Path, tuple[TlogRecord, ...]]:
    copy = tmp_path / "sysid1.tlog"
    shutil.copyfile(GOLDEN[0], copy)
    return copy, _records(GOLDEN[0])


def _damaged(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_truncated_log_keeps_every_whole_record(
    golden: tuple[Path, tuple[TlogRecord, ...]], caplog: pytest.LogCaptureFixture
) -> None:
    path, records = golden
    cut_record = records[len(records) // 2]
    cut_at = cut_record.offset_bytes + STAMP_LEN + 5  # inside the packet
    _damaged(path, path.read_bytes()[:cut_at])
    with caplog.at_level(logging.WARNING, logger="mavlink_bridge.wire.tlog"):
        scan = scan_tlog(path)
    assert len(scan.records) == len(records) // 2
    assert scan.records == records[: len(records) // 2]
    (damage,) = scan.damage
    assert damage.offset_bytes == cut_record.offset_bytes
    assert damage.length_bytes == STAMP_LEN + 5
    assert "truncated" in damage.reason
    assert f"{path}: byte {cut_record.offset_bytes}:" in caplog.text
    # strict: the records before the cut, then an error naming the file and the offset
    seen = []
    with pytest.raises(TlogFormatError) as info:
        for record in read_tlog(path):
            seen.append(record)
    assert len(seen) == len(records) // 2
    assert info.value.path == path and info.value.offset_bytes == cut_record.offset_bytes
    assert str(path) in str(info.value) and f"byte {cut_record.offset_bytes}" in str(info.value)
    # tolerant: the same records, no exception
    assert len(list(read_tlog(path, strict=False))) == len(records) // 2


@pytest.mark.parametrize(
    ("where", "reason"),
    [
        # a payload byte: the CRC fails
        (STAMP_LEN + 12, "bad CRC"),
        # the start marker: no packet after the timestamp
        (STAMP_LEN, "no MAVLink start marker"),
        # the payload length: the packet seems to end elsewhere, so its CRC fails
        (STAMP_LEN + 1, "CRC"),
        # the top byte of the timestamp: a time far from its neighbours
        (0, "implausible timestamp"),
        # a middle byte of the timestamp: plausible, but minutes away from its neighbours
        (4, "out of step with its neighbours"),
    ],
    ids=["payload", "marker", "length", "timestamp-top", "timestamp-middle"],
)
def test_one_corrupted_record_is_skipped_and_reading_resumes(
    golden: tuple[Path, tuple[TlogRecord, ...]], where: int, reason: str
) -> None:
    path, records = golden
    k = len(records) // 3
    data = bytearray(path.read_bytes())
    data[records[k].offset_bytes + where] ^= 0x5A
    scan = scan_tlog(_damaged(path, bytes(data)))
    (damage,) = scan.damage
    assert damage.offset_bytes == records[k].offset_bytes
    assert reason in damage.reason
    assert damage.length_bytes == records[k + 1].offset_bytes - records[k].offset_bytes
    assert scan.records == records[:k] + records[k + 1 :]
    with pytest.raises(TlogFormatError, match=rf"sysid1.tlog: byte {records[k].offset_bytes}:"):
        list(read_tlog(path))


def test_garbage_between_records_is_one_span_and_nothing_is_lost(
    golden: tuple[Path, tuple[TlogRecord, ...]],
) -> None:
    path, records = golden
    k = 100
    at = records[k].offset_bytes
    garbage = bytes(range(256)) * 3  # holds both start markers
    data = path.read_bytes()
    scan = scan_tlog(_damaged(path, data[:at] + garbage + data[at:]))
    (damage,) = scan.damage
    assert (damage.offset_bytes, damage.length_bytes) == (at, len(garbage))
    assert [r.packet for r in scan.records] == [r.packet for r in records]


def test_zeroed_block_loses_only_the_records_it_touches(
    golden: tuple[Path, tuple[TlogRecord, ...]],
) -> None:
    # What a crash can leave in a file whose blocks were allocated but never written.
    path, records = golden
    start, length = 20_000, 4096
    data = bytearray(path.read_bytes())
    data[start : start + length] = bytes(length)
    scan = scan_tlog(_damaged(path, bytes(data)))
    survivors = [
        r
        for r in records
        if r.offset_bytes + STAMP_LEN + len(r.packet) <= start or r.offset_bytes >= start + length
    ]
    assert len(scan.damage) == 1
    assert scan.damage[0].offset_bytes <= start
    assert list(scan.records) == survivors
    assert len(survivors) > len(records) - 100


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    print_blob=False,
)
@given(flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=5))
def test_random_bit_damage_never_invents_records(
    tmp_path: Path, flips: list[tuple[float, int]]
) -> None:
    path = tmp_path / "sysid1.tlog"
    records = GOLDEN_RECORDS
    original = GOLDEN[0].read_bytes()
    data = bytearray(original)
    for fraction, mask in flips:
        data[min(int(fraction * len(data)), len(data) - 1)] ^= mask
    scan = scan_tlog(_damaged(path, bytes(data)))
    by_offset = {r.offset_bytes: r for r in records}
    for record in scan.records:
        # Every record kept is at a golden record's place, and its packet is the golden one
        # when the dialect knows its id (so its CRC was checked). Not detectable, and so
        # not asserted: a flipped low timestamp bit (still plausible), or a flip in the id
        # that makes it unknown (kept, as packets of other dialects are; decoders skip them).
        assert record.offset_bytes in by_offset
        if _message_id(record.packet) in mavlink.mavlink_map:
            assert record.packet == by_offset[record.offset_bytes].packet
    # each flip costs at most the record it hits and the one a bad length runs into
    assert len(scan.records) >= len(records) - 2 * len(flips)

"""Following a .tlog as it grows (``TlogTail``, ``TlogFollower``): the records scan_tlog
reads of the finished file, whatever the sizes of the appended pieces."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavlink_bridge.logs.follower import TlogFollower
from mavlink_bridge.wire.tlog import TlogTail, scan_tlog

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "j3cub-flight" / "sysid2.tlog"
STAMP_LEN = 8


def _grow(source: bytes, target: Path, pieces: list[int], tail: TlogTail) -> list[tuple[int, int]]:
    """Append ``source`` to ``target`` in pieces of the given sizes (cycled), reading after
    each; returns (offset, timestamp) of every record read."""
    seen: list[tuple[int, int]] = []
    offset = 0
    k = 0
    with target.open("ab") as f:
        while offset < len(source):
            size = pieces[k % len(pieces)]
            f.write(source[offset : offset + size])
            f.flush()
            offset += size
            k += 1
            seen += [(r.offset_bytes, r.timestamp_us) for r in tail.read()]
    return seen


@pytest.mark.parametrize(
    "pieces",
    [[1], [7, 3, 50], [4096], [10**7]],
    ids=["byte by byte", "odd pieces", "4 KiB", "whole file"],
)
def test_a_growing_log_yields_the_records_of_the_finished_file(
    tmp_path: Path, pieces: list[int]
) -> None:
    data = GOLDEN.read_bytes()[: 40_000 if pieces == [1] else None]
    target = tmp_path / "growing.tlog"
    tail = TlogTail(target)
    assert tail.read() == []  # not created yet
    seen = _grow(data, target, pieces, tail)
    expected = [(r.offset_bytes, r.timestamp_us) for r in scan_tlog(target).records]
    assert seen == expected and len(seen) > 500
    assert tail.damage == []  # a record still being written is not damage


@pytest.mark.parametrize("piece", [1, 333], ids=["byte by byte", "333 bytes"])
def test_damage_in_a_growing_log_is_skipped_and_reported(tmp_path: Path, piece: int) -> None:
    data = bytearray(GOLDEN.read_bytes()[:30_000])
    golden = scan_tlog(GOLDEN).records
    victim = next(r for r in golden if r.offset_bytes > 10_000)
    data[victim.offset_bytes + STAMP_LEN + 12] ^= 0xFF  # a payload byte: its CRC fails
    target = tmp_path / "damaged.tlog"
    tail = TlogTail(target)
    seen = _grow(bytes(data), target, [piece], tail)
    expected = [
        (r.offset_bytes, r.timestamp_us)
        for r in golden
        if r.offset_bytes + STAMP_LEN + len(r.packet) <= len(data) and r is not victim
    ]
    assert seen == expected
    assert [d.offset_bytes for d in tail.damage] == [victim.offset_bytes]
    assert "CRC" in tail.damage[0].reason


def test_follower_tracks_its_aircraft_as_the_log_grows(tmp_path: Path) -> None:
    data = GOLDEN.read_bytes()
    target = tmp_path / "sysid2.tlog"
    follower = TlogFollower(target, 2)
    half = len(data) // 2 + 5  # cuts a record
    target.write_bytes(data[:half])
    first = len(follower.poll().track)
    with target.open("ab") as f:
        f.write(data[half:])
    log = follower.poll()
    whole = TlogFollower(GOLDEN, 2).poll()
    assert 0 < first < len(log.track) == len(whole.track) > 100
    assert log.track == whole.track
    assert log.custom_modes == whole.custom_modes and log.failsafe == whole.failsafe
    assert all(a.time_s < b.time_s for a, b in zip(log.track, log.track[1:], strict=False))

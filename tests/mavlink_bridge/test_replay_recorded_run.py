"""Replay of the recorded ``formation run`` (tests/data/j3cub-run/, tests/data/record_run.py).

The guidance nodes' own logs (guide/guide-agent<i>.tlog) are replayed through a link and
node built as ``formation guide`` builds them; the commands must come out bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
from pathlib import Path

import pytest

from formation_cli.guide_command import add_link_arguments, guide_link_config, node_config
from guidance.mission import Mission, load_mission
from guidance.node import GuidanceNode
from mavlink_bridge.companion.link import GuidanceLink
from mavlink_bridge.companion.replay import (
    ReplayError,
    ReplayResult,
    compare_commands,
    replay_link,
)
from mavlink_bridge.wire.tlog import TlogFormatError, read_tlog, scan_tlog

REPO = Path(__file__).resolve().parents[2]
RUN = REPO / "tests" / "data" / "j3cub-run"
CACHE = REPO / ".formation-cache" / "gains"


def _guide_args(agent: int) -> argparse.Namespace:
    # What `formation run` starts each `formation guide` with: the command line's defaults.
    parser = argparse.ArgumentParser()
    add_link_arguments(parser)
    args = parser.parse_args([])
    args.agent = agent
    return args


def _replay(records: list[tuple[int, bytes]], mission: Mission, agent: int) -> ReplayResult:
    # The gains flown (designed again here they could differ in the last digits).
    config = node_config(mission, agent, CACHE, 10.0, 3.0, RUN / "gains.json")
    link_config = guide_link_config(mission, _guide_args(agent), None)
    return replay_link(
        records,
        agent + 1,
        lambda local_s: GuidanceLink(link_config, GuidanceNode(config), local_s),
    )


def _records(path: Path) -> list[tuple[int, bytes]]:
    return list(read_tlog(path))


@pytest.mark.parametrize(
    "agent",
    [
        0,  # the leader of the triangle (sysid 1)
        1,  # a follower with four neighbours (sysid 2)
    ],
)
def test_replaying_the_recorded_run_reproduces_every_command_exactly(agent: int) -> None:
    mission = load_mission(RUN / "mission.yaml")
    result = _replay(_records(RUN / "guide" / f"guide-agent{agent}.tlog"), mission, agent)
    kinds = {c.kind for c in result.recorded}
    assert kinds == {"SET_ATTITUDE_TARGET", "GUIDED_CHANGE_SPEED"}
    assert len(result.recorded) > 300  # ~10 Hz banks over 29 s of flight
    comparison = compare_commands(result, {})
    assert comparison.missing == 0 and comparison.extra == 0
    assert comparison.paired == len(result.recorded) == len(result.replayed)
    assert comparison.identical == comparison.paired
    assert comparison.first_divergence is None
    assert all(f.max_abs == 0.0 for f in comparison.fields)


def test_a_ten_percent_gain_change_is_caught_at_the_first_bank_it_changes() -> None:
    mission = load_mission(RUN / "mission.yaml")
    changed = dataclasses.replace(mission, gain_scale=mission.gain_scale * 1.1)
    records = _records(RUN / "guide" / "guide-agent1.tlog")
    same = compare_commands(_replay(records, mission, 1), {})
    result = _replay(records, changed, 1)
    comparison = compare_commands(result, {"roll_rad": 1e-3, "speed_m_s": 0.05})
    assert not comparison.within_tolerance
    first = comparison.first_divergence
    assert first is not None and first.autopilot_time_s is not None
    roll = next(f for f in comparison.fields if f.field == "roll_rad")
    assert roll.max_abs > 1e-2  # a 10 % gain on a formation error of ~100 m
    assert roll.rms > 1e-3
    # The unchanged code had nothing to report at that instant.
    assert same.first_divergence is None
    # The first divergence named is the earliest bank beyond 1e-3 rad, found by hand here
    # (banks saturated at the roll limit early on do not change with the gain).
    replayed = {c.local_time_s: dict(c.values) for c in result.replayed if c.kind == first.kind}
    earliest = next(
        c
        for c in result.recorded
        if c.kind == "SET_ATTITUDE_TARGET"
        and abs(replayed[c.local_time_s]["roll_rad"] - dict(c.values)["roll_rad"]) > 1e-3
    )
    assert first.kind == "SET_ATTITUDE_TARGET"
    assert first.local_time_s == earliest.local_time_s
    assert first.autopilot_time_s == earliest.autopilot_time_s
    assert "roll_rad recorded" in first.description


def test_a_truncated_guide_log_replays_its_readable_part(tmp_path: Path) -> None:
    source = RUN / "guide" / "guide-agent0.tlog"
    data = source.read_bytes()
    cut = len(data) // 2 + 5  # inside a record, most likely not at its start
    truncated = tmp_path / "guide-agent0.tlog"
    truncated.write_bytes(data[:cut])
    shutil.copyfile(RUN / "mission.yaml", tmp_path / "mission.yaml")
    scan = scan_tlog(truncated)
    assert len(scan.damage) == 1
    offset = scan.damage[0].offset_bytes
    assert cut - 300 < offset < cut  # the last record, started and not finished
    with pytest.raises(TlogFormatError, match=rf"guide-agent0\.tlog: byte {offset}:"):
        list(read_tlog(truncated))
    readable = [(r.timestamp_us, r.packet) for r in scan.records]
    mission = load_mission(RUN / "mission.yaml")
    result = _replay(readable, mission, 0)
    whole = _replay(_records(source), mission, 0)
    assert 0 < len(result.recorded) < len(whole.recorded)
    comparison = compare_commands(result, {})
    assert comparison.identical == len(result.recorded)
    # The readable part is the whole log's beginning, command for command.
    assert result.recorded == whole.recorded[: len(result.recorded)]


def test_a_log_without_the_nodes_commands_is_refused() -> None:
    # sysid1.tlog is the endpoint's log; agent 1's node (sysid 2) sent nothing on it.
    mission = load_mission(RUN / "mission.yaml")
    with pytest.raises(ReplayError, match="no steering command from system 2"):
        _replay(_records(RUN / "sysid1.tlog"), mission, 1)

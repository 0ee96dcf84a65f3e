"""The lines `formation guide` prints for its supervisor (formation_cli/guide_lines.py)."""

from __future__ import annotations

import pytest

from formation_cli.guide_lines import (
    GuideLine,
    GuideState,
    parse_guide_line,
    steering_line,
    waiting_line,
)


def test_each_line_reads_back_as_what_it_announces() -> None:
    assert waiting_line(2, "udpout:127.0.0.1:15502") == (
        "agent 2 waiting for its autopilot on udpout:127.0.0.1:15502"
    )
    assert steering_line(5) == "agent 5 steering"
    assert parse_guide_line(waiting_line(2, "udpout:127.0.0.1:15502") + "\n") == GuideLine(
        2, GuideState.WAITING, "udpout:127.0.0.1:15502"
    )
    assert parse_guide_line(steering_line(5)) == GuideLine(5, GuideState.STEERING)


@pytest.mark.parametrize(
    "line",
    [
        "",
        "ready",
        "agent 0 sysid 1 udpout:127.0.0.1:15500",  # the SITL's announcement
        "agent x steering",
        "agent 1 steering now",
        "12:00:00 INFO mavlink_bridge.companion.link: sysid 1: steering (ardupilot profile)",
        "agent 0: ardupilot profile, adsb neighbours [1, 2], link udpout:127.0.0.1:1",
    ],
)
def test_other_lines_are_no_announcement(line: str) -> None:
    assert parse_guide_line(line) is None

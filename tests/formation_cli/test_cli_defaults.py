"""One default per setting: `formation guide` and `formation replay` fly what a library
caller of NodeConfig and LinkConfig gets (issue 9: the speed threshold was 0.5 m/s in
the link and 0.1 m/s on the command line)."""

from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path

import pytest

from formation_cli.main import build_parser
from formation_cli.run_orchestration import sitl_argv
from guidance.node import NodeConfig
from mavlink_bridge.companion.link import LinkConfig
from mavlink_bridge.companion.profiles import DEFAULT_SPEED_THRESHOLD_M_S, SteeringProfile
from tests.conftest import MISSIONS_DIR

TRIANGLE = MISSIONS_DIR / "j3cub-triangle.yaml"

SETTINGS = [
    # (command-line dest, dataclass, field)
    ("profile", LinkConfig, "profile"),
    ("neighbours", LinkConfig, "neighbours"),
    ("heartbeat_timeout_s", LinkConfig, "heartbeat_timeout_s"),
    ("speed_threshold_m_s", LinkConfig, "speed_threshold_m_s"),
    ("reposition_period_s", LinkConfig, "reposition_period_s"),
    ("reposition_lead_s", LinkConfig, "reposition_lead_s"),
    ("rate_hz", NodeConfig, "rate_hz"),
    ("neighbour_timeout_s", NodeConfig, "neighbour_timeout_s"),
]


def _default(config_class: type, name: str) -> object:
    (f,) = [f for f in dataclasses.fields(config_class) if f.name == name]
    return f.default


@pytest.mark.parametrize("command", ["guide", "replay"])
@pytest.mark.parametrize(("dest", "config_class", "name"), SETTINGS)
def test_command_line_defaults_are_the_library_defaults(
    command: str, dest: str, config_class: type, name: str
) -> None:
    parser = build_parser([command])
    subparsers = next(a for a in parser._actions if a.dest == "command")
    sub = subparsers.choices[command]  # type: ignore[index]
    assert sub.get_default(dest) == _default(config_class, name)


def test_the_profile_and_the_link_share_the_speed_threshold() -> None:
    assert _default(LinkConfig, "speed_threshold_m_s") == DEFAULT_SPEED_THRESHOLD_M_S
    signature = inspect.signature(SteeringProfile)
    assert signature.parameters["speed_threshold_m_s"].default == DEFAULT_SPEED_THRESHOLD_M_S


def test_run_leaves_the_adsb_rate_to_the_mission_unless_given(tmp_path: Path) -> None:
    # `formation run`'s --adsb-rate-hz defaulted to 5 and, over UDP, always overrode the
    # mission's links.adsb_rate_hz (in memory it was ignored); now absent means the mission's.
    run = next(a for a in build_parser(["run"])._actions if a.dest == "command")
    assert run.choices["run"].get_default("adsb_rate_hz") is None  # type: ignore[index]
    unset = sitl_argv(TRIANGLE, 15500, 10.0, tmp_path, None, 60.0)
    given = sitl_argv(TRIANGLE, 15500, 10.0, tmp_path, 2.0, 60.0)
    assert "--adsb-rate-hz" not in unset
    assert given[given.index("--adsb-rate-hz") + 1] == "2"

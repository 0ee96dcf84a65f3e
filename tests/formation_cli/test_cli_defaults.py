"""One default per setting: `formation guide` and `formation replay` fly what a library
caller of NodeConfig and LinkConfig gets (issue 9: the speed threshold was 0.5 m/s in
the link and 0.1 m/s on the command line)."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from formation_cli.main import build_parser
from guidance.node import NodeConfig
from mavlink_bridge.companion.link import LinkConfig
from mavlink_bridge.companion.profiles import DEFAULT_SPEED_THRESHOLD_M_S, SteeringProfile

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

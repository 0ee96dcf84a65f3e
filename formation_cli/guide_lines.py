"""The lines ``formation guide`` prints on stdout, and their parser: for whoever starts it.

Logging goes to stderr; stdout carries two plain lines, each printed once, that a user
reads and a supervisor (``formation run``) waits for, as it waits for ``formation sitl``'s
``ready``::

    agent 2 waiting for its autopilot on udpout:127.0.0.1:15502
    agent 2 steering

The first comes once the mission and the gains are loaded and the link is about to open;
the second once the node has sent its first steering command to its autopilot (its
steering mode engaged, the law evaluated). This module imports nothing heavy: it is part
of the companion program.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum


class GuideState(Enum):
    """What a guidance process announces."""

    WAITING = "waiting for its autopilot on"
    """Loaded; the link to the autopilot opens next."""
    STEERING = "steering"
    """The first steering command went to the autopilot: the ready line."""


@dataclass(frozen=True)
class GuideLine:
    """One announcement."""

    agent: int
    """Agent index (system id - 1)."""
    state: GuideState
    connection: str | None = None
    """The autopilot link (WAITING only)."""


def waiting_line(agent: int, connection: str) -> str:
    """``agent I waiting for its autopilot on CONNECTION``."""
    return f"agent {agent} {GuideState.WAITING.value} {connection}"


def steering_line(agent: int) -> str:
    """``agent I steering``: the ready line."""
    return f"agent {agent} {GuideState.STEERING.value}"


_PATTERN = re.compile(
    rf"^agent (\d+) (?:{re.escape(GuideState.WAITING.value)} (\S+)|"
    rf"({re.escape(GuideState.STEERING.value)}))$"
)


def parse_guide_line(line: str) -> GuideLine | None:
    """The announcement a stdout line holds, or None for any other line."""
    match = _PATTERN.match(line.strip())
    if match is None:
        return None
    agent = int(match.group(1))
    if match.group(3) is not None:
        return GuideLine(agent, GuideState.STEERING)
    return GuideLine(agent, GuideState.WAITING, match.group(2))

"""A node that never steers says why (issue 15), on the in-memory network.

One STAND-IN aircraft behind its sans-I/O endpoint and one guidance link, joined by
:class:`mavlink_bridge.network.memory.MemoryNetwork` on the simulated clock: no sockets, no
wall clock. Each case breaks one thing (the signing keys, the autopilot itself, the
position stream, the mode command) and checks that the one warning (or the start-up
error) names it.
"""

from __future__ import annotations

import logging

import pytest
from link_network import KEY_A, KEY_B, one_link_network

from guidance.mission import LinkFault
from mavlink_bridge.companion.link import AutopilotNotFoundError, LinkPhase

LOGGER = "mavlink_bridge.companion.link"


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [
        r.getMessage()
        for r in caplog.records
        if r.name == LOGGER and "never steered" in r.getMessage()
    ]


def test_a_node_that_steers_does_not_warn(caplog: pytest.LogCaptureFixture) -> None:
    net = one_link_network(KEY_A, KEY_A)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(35.0)
    assert net.links[0].phase is LinkPhase.STEERING
    assert _warnings(caplog) == []
    assert net.links[0].not_steering_reasons() == []


def test_a_node_with_another_key_names_the_signing_mismatch() -> None:
    # The endpoint answers (a wrong key still gets telemetry, as ArduPilot's ports do) but
    # every packet fails verification: the link never sees a HEARTBEAT, and says why.
    net = one_link_network(KEY_A, KEY_B)
    with pytest.raises(AutopilotNotFoundError) as caught:
        net.run(12.0)
    message = str(caught.value)
    assert "no HEARTBEAT from system 1" in message
    assert "packets signed with another key: check --signing-key" in message
    assert net.links[0].counters.signed_other_key >= 10  # its HEARTBEATs at 1 Hz


def test_the_warning_after_the_set_time_names_the_signing_mismatch(
    caplog: pytest.LogCaptureFixture,
) -> None:
    net = one_link_network(KEY_A, KEY_B, heartbeat_timeout_s=60.0)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(29.0)
        assert _warnings(caplog) == []  # not before the set time
        net.run(6.0)
    (warning,) = _warnings(caplog)  # once
    assert "never steered in 30 s since start" in warning
    assert "no HEARTBEAT from the autopilot (system 1, component 1)" in warning
    assert "packets signed with another key: check --signing-key" in warning


def test_a_node_without_the_key_says_its_commands_are_refused(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # Issue 15: it used to log only "limits not reported" and exit 0. The node reads the
    # signed telemetry but its unsigned requests and DO_SET_MODE are refused.
    net = one_link_network(KEY_A, None)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(31.0)
    (warning,) = _warnings(caplog)
    assert "mode not engaged: the autopilot is in CRUISE, not GUIDED" in warning
    assert "0 answered" in warning
    assert "parameters missing: ROLL_LIMIT_DEG" in warning
    assert "signed packets while this node has no signing key" in warning
    assert "pass --signing-key" in warning


def test_a_signing_node_names_an_autopilot_that_does_not_sign(
    caplog: pytest.LogCaptureFixture,
) -> None:
    net = one_link_network(None, KEY_A, heartbeat_timeout_s=60.0)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(31.0)
    (warning,) = _warnings(caplog)
    assert "unsigned packets while signing is on" in warning


def test_no_autopilot_is_named(caplog: pytest.LogCaptureFixture) -> None:
    # The endpoint never hears the node, so never answers (as an autopilot that is off).
    unheard = LinkFault("autopilot", "up", loss_percent=100)
    net = one_link_network(None, None, faults=(unheard,), heartbeat_timeout_s=60.0)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(31.0)
    (warning,) = _warnings(caplog)
    assert warning.endswith("no HEARTBEAT from the autopilot (system 1, component 1)")


def test_no_position_stream_is_named(caplog: pytest.LogCaptureFixture) -> None:
    no_position = LinkFault(
        "autopilot", "down", messages=("GLOBAL_POSITION_INT",), loss_percent=100
    )
    net = one_link_network(None, None, faults=(no_position,))
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(31.0)
    (warning,) = _warnings(caplog)
    assert "no position stream: no GLOBAL_POSITION_INT from the autopilot (asked for" in warning


def test_a_mode_that_is_never_engaged_is_named(caplog: pytest.LogCaptureFixture) -> None:
    # Every COMMAND_LONG from the node is lost: the parameters come, GUIDED never does.
    no_commands = LinkFault("autopilot", "up", messages=("COMMAND_LONG",), loss_percent=100)
    net = one_link_network(None, None, faults=(no_commands,))
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(31.0)
    (warning,) = _warnings(caplog)
    assert "mode not engaged: the autopilot is in CRUISE, not GUIDED (DO_SET_MODE sent" in warning
    assert "parameters missing" not in warning

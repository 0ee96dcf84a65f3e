"""An autopilot restart, then a ground station selecting the steering mode: the node resumes.

Issue 15: after ``formation sitl`` was restarted, every node stopped steering for good. The
node keeps its rule (it never takes the mode back by itself); ``formation run``, which owns
the simulator, selects it again as a ground station would
(:class:`~mavlink_bridge.companion.mode_select.ModeSelector` through the SITL's ground
station router). On the in-memory network, no sockets, simulated clock.
"""

from __future__ import annotations

import dataclasses
import logging

import pytest
from link_network import KEY_A, one_link_network

from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.autopilot.gcs import GcsRouter
from mavlink_bridge.autopilot.vehicle import aircraft_states
from mavlink_bridge.companion.link import LinkPhase
from mavlink_bridge.companion.mode_select import ModeSelector
from mavlink_bridge.network.memory import MemoryNetwork
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.signing import SigningConfig


def _restart_autopilot(net: MemoryNetwork) -> None:
    """Endpoint 0 restarts: a fresh one, its boot clock from 0, in CRUISE, streaming nothing
    until asked (as ArduPlane SITL and ``formation sitl``)."""
    old = net.endpoints[0]
    config = dataclasses.replace(old.config, initial_stream_rate_hz=0.0)
    state = aircraft_states(net.fleet.state())[0]
    net.endpoints[0] = AutopilotEndpoint(config, state, net.time_s)


def _select_steering_mode(
    net: MemoryNetwork, signing: SigningConfig | None, max_s: float = 5.0
) -> ModeSelector:
    router = GcsRouter(net.endpoints)
    selector = ModeSelector([1], "ardupilot", signing)
    end_s = net.time_s + max_s
    while not selector.done and net.time_s < end_s:
        for packet in selector.poll(net.time_s):
            replies, _ = router.receive(packet, net.time_s)
            for reply in replies:
                selector.receive(reply)
        net.step()
    return selector


@pytest.mark.parametrize("signing", [None, KEY_A], ids=["unsigned", "signed"])
def test_after_a_restart_the_node_resumes_when_the_mode_is_selected_again(
    signing: SigningConfig | None, caplog: pytest.LogCaptureFixture
) -> None:
    net = one_link_network(signing, signing)
    net.run(20.0)
    link = net.links[0]
    assert link.phase is LinkPhase.STEERING
    _restart_autopilot(net)
    with caplog.at_level(logging.WARNING, logger="mavlink_bridge.companion.link"):
        net.run(5.0)
    assert link.reboots == 1 and link.phase is LinkPhase.PAUSED
    assert "autopilot rebooted" in caplog.text
    paused_steering = link.counters.steering_messages
    net.run(2.0)
    assert link.counters.steering_messages == paused_steering  # never takes it back itself
    assert net.endpoints[0].mode == PlaneMode.CRUISE
    selector = _select_steering_mode(net, signing)
    assert selector.done and selector.refused == {}
    net.run(2.0)
    assert link.phase is LinkPhase.STEERING
    assert net.endpoints[0].mode == PlaneMode.GUIDED
    assert link.counters.steering_messages > paused_steering + 10
    assert not net.endpoints[0].failsafe_active


def test_an_unsigned_ground_station_cannot_select_the_mode_of_a_signing_autopilot() -> None:
    net = one_link_network(KEY_A, KEY_A)
    net.run(10.0)
    _restart_autopilot(net)
    net.run(3.0)
    selector = _select_steering_mode(net, None, max_s=3.0)
    assert not selector.done and selector.sent >= 3
    assert net.links[0].phase is LinkPhase.PAUSED

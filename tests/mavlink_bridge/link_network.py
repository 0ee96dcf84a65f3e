"""One STAND-IN aircraft behind its sans-I/O endpoint and one guidance link, joined by the
in-memory network on the simulated clock (no sockets, no wall clock)."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

from bridge_harness import make_harness

from guidance.gain_cache import designed_gains
from guidance.mission import LinkFault, formation_law, load_mission
from guidance.node import GuidanceNode, NodeConfig
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.companion.link import GuidanceLink, LinkConfig
from mavlink_bridge.companion.profiles import VehicleLimits
from mavlink_bridge.network.memory import MemoryNetwork
from mavlink_bridge.wire.signing import SigningConfig

MISSION = Path(__file__).resolve().parents[2] / "missions" / "j3cub-triangle.yaml"
CACHE = Path(__file__).resolve().parents[2] / ".formation-cache" / "gains"
FALLBACK = VehicleLimits(math.radians(33.0), 24.0, 38.0)
KEY_A = SigningConfig(hashlib.sha256(b"key A").digest(), initial_timestamp=1)
KEY_B = SigningConfig(hashlib.sha256(b"key B").digest(), initial_timestamp=1)


def one_link_network(
    endpoint_signing: SigningConfig | None,
    node_signing: SigningConfig | None,
    *,
    faults: tuple[LinkFault, ...] = (),
    heartbeat_timeout_s: float = 10.0,
    initial_stream_rate_hz: float = 0.0,
) -> MemoryNetwork:
    """The network, started at simulated time 0; ``faults`` act on the autopilot link."""
    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    harness = make_harness(1, signing=endpoint_signing)
    if initial_stream_rate_hz:
        # What the autopilot streams before anyone asks (ArduPilot's SRx_ defaults).
        old = harness.endpoints[0]
        streaming = dataclasses.replace(old.config, initial_stream_rate_hz=initial_stream_rate_hz)
        harness.endpoints[0] = AutopilotEndpoint(streaming, harness.states()[0], harness.now_s)
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    config = LinkConfig(
        target_system=1,
        fallback_limits=FALLBACK,
        signing=node_signing,
        heartbeat_timeout_s=heartbeat_timeout_s,
        never_steered_warning_s=30.0,
    )
    link = GuidanceLink(config, node, harness.now_s)
    return MemoryNetwork(
        harness.fleet,
        harness.endpoints,
        [link],
        step_s=harness.step_s,
        unix_time_at_start_s=harness.now_s,
        faults=faults,
    )

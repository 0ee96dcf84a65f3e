"""A stopping ``formation guide`` sets PX4's FW_AIRSPD_TRIM back, over a real UDP link.

The SITL endpoint's PX4 personality on 127.0.0.1 (free port), the node's link through
:func:`mavlink_bridge.companion.transport.run_link` as ``formation guide`` runs it: once
``stop`` is set the transport keeps the link open until the start-up trim is echoed back.
The real PX4 SITL of issue 14 kept the old node's last speed command (14.843 m/s for a
trim of 15) after the node stopped.
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import pytest
from sitl_thread import SitlThread

from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import GuidanceNode, NodeConfig
from mavlink_bridge.autopilot.px4_personality import Px4Endpoint
from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.companion.link import GuidanceLink, LinkConfig, LinkPhase
from mavlink_bridge.companion.profiles import VehicleLimits
from mavlink_bridge.companion.transport import run_link

pytestmark = pytest.mark.network

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def _px4_link() -> GuidanceLink:
    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    config = LinkConfig(
        target_system=1,
        profile="px4",
        fallback_limits=VehicleLimits(math.radians(33.0), 24.0, 38.0),
    )
    return GuidanceLink(config, node, time.time())


def test_stopped_node_sets_fw_airspd_trim_back_over_udp() -> None:
    config = SitlConfig(base_port=0, speedup=5.0, autopilot="px4")
    with SitlThread(line_abreast(3, spacing_m=100.0, airspeed_m_s=26.0), config) as sitl:
        endpoint = sitl.runner.endpoints[0]
        assert isinstance(endpoint, Px4Endpoint)
        at_start = float(endpoint.params["FW_AIRSPD_TRIM"])
        link = _px4_link()

        async def scenario() -> None:
            stop = asyncio.Event()
            node = asyncio.create_task(run_link(link, f"udpout:127.0.0.1:{sitl.ports[0]}", stop))
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 30.0
            try:
                while not (
                    link.phase is LinkPhase.STEERING
                    and abs(float(endpoint.params["FW_AIRSPD_TRIM"]) - at_start) > 0.1
                ):
                    assert not node.done(), "the node's link ended"
                    if loop.time() > deadline:
                        raise AssertionError(f"FW_AIRSPD_TRIM never written: {link.phase}")
                    await asyncio.sleep(0.02)
            finally:
                stop.set()
                await asyncio.wait_for(node, 15.0)

        asyncio.run(scenario())
        assert link.profile is not None and link.profile.trim_restored
        assert float(endpoint.params["FW_AIRSPD_TRIM"]) == pytest.approx(at_start, abs=1e-4)

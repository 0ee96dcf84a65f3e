"""A mission flown over MAVLink in one process: the in-memory network, built from a mission.

The same pieces as ``formation run`` over UDP: the mission's JSBSim fleet, one
ArduPlane-like endpoint per aircraft (:func:`mavlink_bridge.autopilot.sitl.build_endpoints`)
and one guidance node and link per UAV (:mod:`mavlink_bridge.companion.mission_config`),
joined by :class:`mavlink_bridge.network.memory.MemoryNetwork` on the simulated clock.
With the same mission, gains and seeds a run is the same to the bit, whatever the machine.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from closed_loop.mission_fleet import build_fleet
from guidance.gain_record import GainDesign
from guidance.mission import LinksConfig, Mission
from guidance.node import GuidanceNode
from mavlink_bridge.autopilot.adsb import AdsbConfig
from mavlink_bridge.autopilot.fleet_vehicle import FLEET_STEP_S, FdmFleetVehicle
from mavlink_bridge.autopilot.sitl import SitlConfig, build_endpoints
from mavlink_bridge.autopilot.vehicle import VehicleFleet
from mavlink_bridge.companion import mission_config
from mavlink_bridge.companion.link import GuidanceLink
from mavlink_bridge.network.faults import fault_generator
from mavlink_bridge.network.memory import MemoryLogs, MemoryNetwork

MEMORY_EPOCH_S = 1_893_456_000.0
"""The Unix time that simulated time 0 stands for in an in-memory run (2030-01-01 UTC):
fixed, so that two runs write the same bytes; the logs' stamps are still Unix time."""


def adsb_config(links: LinksConfig | None, rate_hz: float | None = None) -> AdsbConfig:
    """The ADS-B settings of a mission's ``links`` section, defaults where it says nothing;
    ``rate_hz`` (``formation run --adsb-rate-hz``) overrides the section's rate."""
    defaults = AdsbConfig()
    if links is None:
        return defaults if rate_hz is None else AdsbConfig(rate_hz=rate_hz)
    if rate_hz is None:
        rate_hz = defaults.rate_hz if links.adsb_rate_hz is None else links.adsb_rate_hz
    return AdsbConfig(
        radius_m=defaults.radius_m if links.adsb_radius_m is None else links.adsb_radius_m,
        rate_hz=rate_hz,
        position_noise_m=(
            defaults.position_noise_m if links.adsb_noise_m is None else links.adsb_noise_m
        ),
    )


def memory_network(
    mission: Mission,
    design: GainDesign,
    *,
    seed: int = 0,
    tlog_dir: Path | None = None,
    fleet: VehicleFleet | None = None,
    link_settings: dict[str, Any] | None = None,
    node_settings: dict[str, Any] | None = None,
    unix_time_at_start_s: float = MEMORY_EPOCH_S,
    stage_designs: tuple[GainDesign, ...] | None = None,
    adsb_rate_hz: float | None = None,
) -> MemoryNetwork:
    """The mission's fleet, endpoints and guidance links on one in-memory network.

    ``seed`` draws the turbulence, the ADS-B noise and the link faults (independent child
    generators, as ``formation sitl --seed`` does for the first two). ``tlog_dir`` gets
    ``sysid<N>.tlog`` and ``guide-agent<i>.tlog``, as ``formation run`` lays them out in its
    ``tlogs/``. ``fleet`` replaces the mission's JSBSim fleet (tests: the stand-in);
    ``link_settings`` and ``node_settings`` are LinkConfig and NodeConfig fields for every
    agent (e.g. ``{"profile": "velocity"}``). The mission's ``links.faults`` are injected.
    ``stage_designs``: the gains of every stage of the mission's shape_sequence.
    ``adsb_rate_hz`` overrides the mission's ADS-B report rate.
    """
    fleet_rng, adsb_rng = np.random.default_rng(seed).spawn(2)
    links = mission.links
    fault_rng = fault_generator(None if links is None else links.fault_seed, seed)
    if fleet is None:
        fleet = FdmFleetVehicle(build_fleet(mission, rng=fleet_rng))
    profile = (link_settings or {}).get("profile", "ardupilot")
    sitl = SitlConfig(
        step_s=FLEET_STEP_S,
        adsb=adsb_config(links, adsb_rate_hz),
        autopilot="px4" if profile == "px4" else "ardupilot",
    )
    endpoints = build_endpoints(fleet, sitl, unix_time_at_start_s, None, adsb_rng)
    guidance_links = []
    for agent in range(mission.agent_count):
        node = GuidanceNode(
            mission_config.node_config(
                mission, design, agent, stage_designs, **(node_settings or {})
            )
        )
        config = mission_config.link_config(mission, agent, **(link_settings or {}))
        guidance_links.append(GuidanceLink(config, node, unix_time_at_start_s))
    logs = MemoryLogs(
        endpoint_tlog_dir=tlog_dir,
        link_tlog_paths=(
            None
            if tlog_dir is None
            else [tlog_dir / f"guide-agent{i}.tlog" for i in range(mission.agent_count)]
        ),
    )
    return MemoryNetwork(
        fleet,
        endpoints,
        guidance_links,
        step_s=sitl.step_s,
        unix_time_at_start_s=unix_time_at_start_s,
        faults=() if links is None else links.faults,
        rng=fault_rng,
        logs=logs,
    )

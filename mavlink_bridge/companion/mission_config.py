"""A mission's guidance node and link settings for one agent: the one place they are built.

``formation guide``, ``formation replay``, the in-memory network and the tests all build a
UAV's :class:`~guidance.node.NodeConfig` and :class:`~mavlink_bridge.companion.link.LinkConfig`
here, so every caller flies the same settings (defaults are the dataclasses' own).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from guidance.frames import bank_for_turn_rad
from guidance.gain_record import GainDesign
from guidance.member_loss import MemberLossPlan, agent_plan
from guidance.mission import Mission, formation_law, sequence_law
from guidance.node import NodeConfig
from guidance.safety import EntryRates
from guidance.shape_sequence import AgentShapes
from mavlink_bridge.companion.link import GuidanceLinkError, LinkConfig
from mavlink_bridge.companion.profiles import VehicleLimits

logger = logging.getLogger(__name__)
_COURSE_ON_AIRCRAFT_WARNED: set[str] = set()
"""Missions already warned that their course barrier flies an aircraft (once per process)."""


def mission_limits(mission: Mission) -> VehicleLimits:
    """The limits the mission itself implies: its airspeed range and the bank of its
    largest turn rate at its largest speed."""
    limits = mission.law.limits
    roll = float(bank_for_turn_rad(limits.v_max_m_s, limits.omega_max_rad_s))
    return VehicleLimits(roll, limits.v_min_m_s, limits.v_max_m_s)


def node_config(
    mission: Mission,
    design: GainDesign,
    agent: int,
    stage_designs: tuple[GainDesign, ...] | None = None,
    **settings: Any,
) -> NodeConfig:
    """The on-board configuration of ``agent``: its share of ``design``'s gains and the
    mission's law and plan; ``settings`` are other NodeConfig fields (rate_hz, ...).

    A mission with a shape_sequence needs ``stage_designs``, one per stage (stage 0's is
    ``design``): guidance.shape_flight.stage_designs gives them."""
    if not 0 <= agent < mission.agent_count:
        raise GuidanceLinkError(
            f"agent {agent}: the mission has agents 0..{mission.agent_count - 1}"
        )
    law = formation_law(mission, design)
    origin = mission.aircraft.origin if mission.aircraft is not None else None
    return NodeConfig(
        agent=agent,
        gains=law.agent_gains(agent),
        law=mission.law,
        plan=mission.plan,
        origin=origin,
        safety=mission.safety,
        safety_entry=safety_entry_rates(mission),
        shapes=_agent_shapes(mission, stage_designs, agent),
        member_loss=member_loss_plan(mission, design, agent),
        latency_reference_s=mission.latency_reference_s,
        **settings,
    )


def safety_entry_rates(mission: Mission) -> EntryRates | None:
    """How fast the mission's aircraft enter the turning-circle barrier's backup turn: its
    envelope's acceleration limit, and omega_max over the time to roll to the bank limit
    (None without an aircraft or without that barrier: the unicycle's instant entry)."""
    if mission.aircraft is None or mission.safety is None:
        return None
    if mission.safety.barrier == "course" and mission.name not in _COURSE_ON_AIRCRAFT_WARNED:
        _COURSE_ON_AIRCRAFT_WARNED.add(mission.name)
        logger.warning(
            "mission %s: safety.barrier 'course' has no lead states, so on an aircraft it acts "
            "on the states as measured and does not keep safety.distance_m (on JSBSim it came "
            "to a fifth of it: docs/safety.md); fly 'turning_circle' on aircraft",
            mission.name,
        )
    if mission.safety.barrier != "turning_circle":
        return None
    # Only here: the companion loads no fdm module unless a mission filters on an aircraft
    # (fdm.envelope needs no JSBSim).
    from fdm.envelope import load_envelope

    envelope = load_envelope(mission.aircraft.model)
    roll_in_s = envelope.bank_limit_rad / envelope.bank_rate_limit_rad_s
    return EntryRates(
        acceleration_m_s2=envelope.acceleration_limit_m_s2,
        turn_acceleration_rad_s2=mission.law.limits.omega_max_rad_s / roll_in_s,
    )


def _agent_shapes(
    mission: Mission, stage_designs: tuple[GainDesign, ...] | None, agent: int
) -> AgentShapes | None:
    if mission.shape_sequence is None:
        return None
    if stage_designs is None:
        raise GuidanceLinkError(
            f"{mission.source}: a shape_sequence needs the gains of every stage"
        )
    laws = sequence_law(mission, stage_designs).laws
    return AgentShapes(mission.shape_sequence, tuple(law.agent_gains(agent) for law in laws))


def member_loss_plan(mission: Mission, design: GainDesign, agent: int) -> MemberLossPlan | None:
    """``agent``'s share of the designs without each single agent, or None when the mission
    does not enable member loss; GuidanceLinkError if the gains carry no such designs."""
    config = mission.member_loss
    if config is None:
        return None
    if not design.reduced:
        raise GuidanceLinkError(
            f"{mission.source}: guidance.member_loss is on but the gains hold no designs "
            "without each agent: design again (formation design MISSION --export FILE)"
        )
    distances = (
        None if mission.scale_term is None else np.array(mission.scale_term.edge_distances_m)
    )
    return agent_plan(
        design.reduced,
        agent,
        mission.agent_count,
        config.after_s,
        mission.gain_scale,
        mission.graph,
        distances,
    )


def link_config(mission: Mission, agent: int, **settings: Any) -> LinkConfig:
    """The link of ``agent`` (system id agent + 1) with the mission's limits as the fallback
    and its altitude layer, if the mission has layers; ``settings`` are other LinkConfig
    fields (profile, neighbours, signing, ...)."""
    aircraft = mission.aircraft
    if (
        aircraft is not None
        and aircraft.layers_msl_m is not None
        and 0 <= agent < len(aircraft.layers_msl_m)
    ):
        settings = {"altitude_msl_m": aircraft.altitude_of(agent), **settings}
    return LinkConfig(target_system=agent + 1, fallback_limits=mission_limits(mission), **settings)

"""A JSBSim fleet built from a mission, and its state in the mission's ENU frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fdm import Fleet, FleetState, Pose, WindConfig
from guidance.errors import MissionError
from guidance.frames import (
    GeodeticOrigin,
    compass_rad_to_enu_yaw_rad,
    enu_m_to_geodetic,
    enu_yaw_rad_to_compass_rad,
    geodetic_to_enu_m,
    ned_to_enu,
)
from guidance.mission import AircraftConfig, Mission

FloatArray = NDArray[np.float64]


def aircraft_config(mission: Mission) -> AircraftConfig:
    """The mission's aircraft section; MissionError if the mission is kinematic only."""
    if mission.aircraft is None:
        raise MissionError(
            f"{mission.source}: aircraft: missing (this mission has no aircraft section, "
            "so it can only be flown on the unicycle model: formation sim)"
        )
    return mission.aircraft


def mission_start_poses(mission: Mission) -> list[Pose]:
    """The mission's initial poses as geodetic poses at the commanded altitude."""
    config = aircraft_config(mission)
    enu = np.column_stack(
        [mission.initial.poses[:, :2], np.full(mission.agent_count, config.altitude_msl_m)]
    )
    lat, lon, _ = enu_m_to_geodetic(enu, config.origin)
    heading = enu_yaw_rad_to_compass_rad(mission.initial.poses[:, 2])
    return [
        Pose(float(la), float(lo), config.altitude_msl_m, float(h))
        for la, lo, h in zip(lat, lon, heading, strict=True)
    ]


def build_fleet(mission: Mission, rng: np.random.Generator | None = None) -> Fleet:
    """The mission's aircraft, trimmed at the desired speed c at their start poses.

    ``rng`` seeds the turbulence of each aircraft (see fdm.Fleet.from_poses).
    """
    config = aircraft_config(mission)
    wind = WindConfig.from_mission(mission.wind)
    return Fleet.from_poses(
        config.model,
        mission_start_poses(mission),
        mission.law.speed_m_s,
        wind=wind,
        rng=rng,
    )


@dataclass(frozen=True, eq=False)
class EnuFleetState:
    """A fleet's state in the mission's local ENU frame, agent axis first."""

    position_m: FloatArray
    """(n, 3) east, north, up of each aircraft from the mission origin, m."""
    velocity_m_s: FloatArray
    """(n, 3) ground velocity, ENU, m/s."""
    yaw_rad: FloatArray
    """(n,) ENU yaw of the heading (from east, counter-clockwise), rad."""
    course_rad: FloatArray
    """(n,) ENU angle of the ground track, rad."""


def enu_state(state: FleetState, origin: GeodeticOrigin) -> EnuFleetState:
    """Convert a fleet's geodetic/NED state into the guidance's frame at ``origin``."""
    position = geodetic_to_enu_m(
        state.latitude_rad, state.longitude_rad, state.altitude_msl_m, origin
    )
    velocity = ned_to_enu(state.velocity_ned_m_s)
    yaw = compass_rad_to_enu_yaw_rad(state.attitude_rad[:, 2])
    course = np.arctan2(velocity[:, 1], velocity[:, 0])
    return EnuFleetState(position, velocity, yaw, course)

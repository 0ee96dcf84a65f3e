"""A JSBSim fleet built from a mission, and its state in the mission's ENU frame."""

from __future__ import annotations

from dataclasses import dataclass, replace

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
from guidance.mission import AircraftConfig, Mission, MissionTurbulence, MissionWind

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
    """The mission's initial poses as geodetic poses, each at its agent's commanded altitude
    (its altitude layer when the mission has them)."""
    config = aircraft_config(mission)
    altitudes = config.altitudes_msl_m(mission.agent_count)
    enu = np.column_stack([mission.initial.poses[:, :2], altitudes])
    lat, lon, _ = enu_m_to_geodetic(enu, config.origin)
    heading = enu_yaw_rad_to_compass_rad(mission.initial.poses[:, 2])
    return [
        Pose(float(la), float(lo), float(alt), float(h))
        for la, lo, alt, h in zip(lat, lon, altitudes, heading, strict=True)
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


DEFAULT_TURBULENCE_WINDSPEED_20FT_M_S = 7.7
"""Wind at 20 ft that sets low-altitude turbulence when a severity is given without one, m/s
(JSBSim's milspec table: moderate turbulence at severity 3)."""


def mission_with_wind(
    mission: Mission,
    north_m_s: float | None = None,
    east_m_s: float | None = None,
    turbulence_severity: int | None = None,
    turbulence_windspeed_20ft_m_s: float | None = None,
) -> Mission:
    """``mission`` with its wind section overridden field by field (None keeps the mission's).

    A severity of 0 removes the turbulence. The content hash is left as the
    file's: callers record the override next to it.
    """
    base = mission.wind
    north = north_m_s if north_m_s is not None else (base.north_m_s if base else 0.0)
    east = east_m_s if east_m_s is not None else (base.east_m_s if base else 0.0)
    down = base.down_m_s if base else 0.0
    turbulence = base.turbulence if base else None
    if turbulence_severity is not None or turbulence_windspeed_20ft_m_s is not None:
        severity = (
            turbulence_severity
            if turbulence_severity is not None
            else (turbulence.severity if turbulence else 0)
        )
        if isinstance(severity, bool) or not 0 <= severity <= 7:
            raise MissionError(f"turbulence severity must be an integer in 0..7, got {severity!r}")
        windspeed = (
            turbulence_windspeed_20ft_m_s
            if turbulence_windspeed_20ft_m_s is not None
            else (
                turbulence.windspeed_20ft_m_s
                if turbulence
                else DEFAULT_TURBULENCE_WINDSPEED_20FT_M_S
            )
        )
        if not (np.isfinite(windspeed) and windspeed >= 0.0):
            raise MissionError(f"turbulence wind speed must be >= 0 m/s, got {windspeed!r}")
        turbulence = MissionTurbulence(severity, float(windspeed)) if severity > 0 else None
    for name, value in (("north", north), ("east", east)):
        if not np.isfinite(value):
            raise MissionError(f"wind {name} component must be finite, got {value!r}")
    wind = MissionWind(float(north), float(east), float(down), turbulence)
    return replace(mission, wind=wind)

"""What the endpoint needs from the aircraft behind it.

The flight-dynamics side (``fdm``) knows nothing of MAVLink. It exposes a fleet that is
stepped together; this module names the structural interface the MAVLink side relies
on (:class:`VehicleFleet`), the command it sends down (``fdm``'s :class:`AutopilotCommand`) and the
per-aircraft snapshot the endpoints read (:class:`VehicleState`). ``fdm``'s fleet
satisfies :class:`VehicleFleet` through the few lines of
:mod:`mavlink_bridge.autopilot.fleet_vehicle`; tests use
:mod:`mavlink_bridge.autopilot.standin_fleet`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

# The command is fdm's own: one definition of what an autopilot is asked to hold (and
# of its validation), used by the flight dynamics and by the endpoint that feeds them.
from fdm.autopilot import AutopilotCommand
from mavlink_bridge.errors import MavlinkBridgeError

__all__ = ["AutopilotCommand"]

FloatArray = npt.NDArray[np.float64]


class VehicleInterfaceError(MavlinkBridgeError, ValueError):
    """A fleet or a command does not have the shape or content the endpoint expects."""


class FlightEnvelope(Protocol):
    """Limits of the airframe (read-only)."""

    @property
    def v_min_m_s(self) -> float: ...
    @property
    def v_max_m_s(self) -> float: ...
    @property
    def omega_max_rad_s(self) -> float: ...
    @property
    def bank_limit_rad(self) -> float: ...


class VehicleFleetState(Protocol):
    """State of the whole fleet, agent axis first (read-only arrays)."""

    @property
    def latitude_rad(self) -> FloatArray:
        """(n,) geodetic latitude, rad."""
        ...

    @property
    def longitude_rad(self) -> FloatArray:
        """(n,) longitude, rad."""
        ...

    @property
    def altitude_msl_m(self) -> FloatArray:
        """(n,) altitude above mean sea level, m."""
        ...

    @property
    def velocity_ned_m_s(self) -> FloatArray:
        """(n, 3) inertial velocity, NED, m/s."""
        ...

    @property
    def attitude_rad(self) -> FloatArray:
        """(n, 3) roll, pitch, yaw (yaw = compass heading), rad."""
        ...

    @property
    def body_rates_rad_s(self) -> FloatArray:
        """(n, 3) body roll, pitch, yaw rates p, q, r, rad/s."""
        ...

    @property
    def airspeed_m_s(self) -> FloatArray:
        """(n,) airspeed, m/s."""
        ...

    @property
    def groundspeed_m_s(self) -> FloatArray:
        """(n,) horizontal ground speed, m/s."""
        ...

    @property
    def throttle(self) -> FloatArray:
        """(n,) throttle, 0..1."""
        ...


class VehicleFleet(Protocol):
    """A fleet of aircraft stepped together in simulated time."""

    @property
    def time_s(self) -> float:
        """Simulated time since the fleet was created, s."""
        ...

    @property
    def envelope(self) -> FlightEnvelope: ...

    def step(self, dt_s: float) -> None:
        """Advance every aircraft by ``dt_s`` seconds of simulated time."""
        ...

    def set_command(self, index: int, command: AutopilotCommand) -> None:
        """Give aircraft ``index`` (0-based agent index) a new command to hold."""
        ...

    def state(self) -> VehicleFleetState: ...


@dataclass(frozen=True)
class VehicleState:
    """One aircraft's state as the endpoint reports it (SI, NED, radians)."""

    latitude_rad: float
    longitude_rad: float
    altitude_msl_m: float
    velocity_ned_m_s: tuple[float, float, float]
    """North, east, down velocity, m/s."""
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    """Compass heading, rad, clockwise from north."""
    body_rates_rad_s: tuple[float, float, float]
    """Body rates p, q, r, rad/s."""
    airspeed_m_s: float
    groundspeed_m_s: float
    throttle: float
    """0..1."""

    @property
    def course_rad(self) -> float:
        """Course over ground, rad clockwise from north (heading when not moving)."""
        north, east, _ = self.velocity_ned_m_s
        if math.hypot(north, east) < 0.1:
            return self.yaw_rad
        return math.atan2(east, north)

    @property
    def climb_rate_m_s(self) -> float:
        """Vertical speed, m/s, positive up."""
        return -self.velocity_ned_m_s[2]


def aircraft_states(state: VehicleFleetState) -> list[VehicleState]:
    """Split a fleet state into per-aircraft snapshots, checking the array shapes."""
    lat = np.asarray(state.latitude_rad, dtype=float)
    n = lat.shape[0] if lat.ndim == 1 else -1
    expected = {
        "latitude_rad": (n,),
        "longitude_rad": (n,),
        "altitude_msl_m": (n,),
        "velocity_ned_m_s": (n, 3),
        "attitude_rad": (n, 3),
        "body_rates_rad_s": (n, 3),
        "airspeed_m_s": (n,),
        "groundspeed_m_s": (n,),
        "throttle": (n,),
    }
    arrays = {name: np.asarray(getattr(state, name), dtype=float) for name in expected}
    for name, shape in expected.items():
        if n < 0 or arrays[name].shape != shape:
            raise VehicleInterfaceError(
                f"fleet state field {name}: expected shape {shape}, got {arrays[name].shape}"
            )
    lon, alt = arrays["longitude_rad"].tolist(), arrays["altitude_msl_m"].tolist()
    vel, att = arrays["velocity_ned_m_s"].tolist(), arrays["attitude_rad"].tolist()
    rates, tas = arrays["body_rates_rad_s"].tolist(), arrays["airspeed_m_s"].tolist()
    gs, thr = arrays["groundspeed_m_s"].tolist(), arrays["throttle"].tolist()
    return [
        VehicleState(
            latitude_rad=la,
            longitude_rad=lon[i],
            altitude_msl_m=alt[i],
            velocity_ned_m_s=(vel[i][0], vel[i][1], vel[i][2]),
            roll_rad=att[i][0],
            pitch_rad=att[i][1],
            yaw_rad=att[i][2],
            body_rates_rad_s=(rates[i][0], rates[i][1], rates[i][2]),
            airspeed_m_s=tas[i],
            groundspeed_m_s=gs[i],
            throttle=thr[i],
        )
        for i, la in enumerate(lat.tolist())
    ]

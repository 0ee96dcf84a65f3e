"""A kinematic STAND-IN for the JSBSim fleet of ``fdm``: not a flight model.

Each aircraft is a unicycle at constant altitude rate limits, obeying an
:class:`~mavlink_bridge.autopilot.vehicle.AutopilotCommand` through first-order lags:
airspeed (time constant ``airspeed_tau_s``), bank (``bank_tau_s``; a turn-rate command is
turned into the coordinated bank atan(V * omega / g)), and altitude (a rate-limited
proportional climb). The heading rate is the coordinated-turn rate g * tan(bank) / V.
It exists so that the MAVLink endpoint can be tested and benchmarked before the JSBSim
fleet is plugged in; its dynamics are deliberately simple and deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.frames import STANDARD_GRAVITY_M_S2, ned_offset_to_geodetic_flat_rad
from mavlink_bridge.autopilot.vehicle import (
    AutopilotCommand,
    FloatArray,
    VehicleInterfaceError,
)


@dataclass(frozen=True)
class StandInEnvelope:
    """Limits of the stand-in airframe."""

    v_min_m_s: float = 12.0
    """Lowest airspeed the model flies, m/s."""
    v_max_m_s: float = 30.0
    """Highest airspeed, m/s."""
    omega_max_rad_s: float = 0.5
    """Largest heading rate, rad/s."""
    bank_limit_rad: float = math.radians(45.0)
    """Largest bank angle, rad."""
    climb_max_m_s: float = 5.0
    """Largest climb or sink rate, m/s."""


@dataclass(frozen=True)
class StandInFleetState:
    """Fleet state, agent axis first; fields as
    :class:`mavlink_bridge.autopilot.vehicle.VehicleFleetState`."""

    latitude_rad: FloatArray
    longitude_rad: FloatArray
    altitude_msl_m: FloatArray
    velocity_ned_m_s: FloatArray
    attitude_rad: FloatArray
    body_rates_rad_s: FloatArray
    airspeed_m_s: FloatArray
    groundspeed_m_s: FloatArray
    throttle: FloatArray


class StandInFleet:
    """n kinematic aircraft stepped together (satisfies ``VehicleFleet``)."""

    def __init__(
        self,
        origin_latitude_rad: float,
        origin_longitude_rad: float,
        north_m: FloatArray,
        east_m: FloatArray,
        altitude_msl_m: FloatArray,
        heading_rad: FloatArray,
        airspeed_m_s: FloatArray,
        envelope: StandInEnvelope | None = None,
        airspeed_tau_s: float = 2.0,
        bank_tau_s: float = 0.5,
        altitude_gain_1_s: float = 0.3,
    ) -> None:
        """Aircraft at NED offsets (m) from an origin, each array of shape (n,)."""
        arrays = [north_m, east_m, altitude_msl_m, heading_rad, airspeed_m_s]
        arrays = [np.array(a, dtype=float) for a in arrays]
        n = arrays[0].shape[0] if arrays[0].ndim == 1 else 0
        if n == 0 or any(a.shape != (n,) for a in arrays):
            raise VehicleInterfaceError(
                f"StandInFleet needs five arrays of the same shape (n,), got "
                f"{[a.shape for a in arrays]}"
            )
        self._origin = (origin_latitude_rad, origin_longitude_rad)
        self._north_m, self._east_m, self._alt_m, self._heading_rad, self._tas_m_s = arrays
        self.envelope = envelope or StandInEnvelope()
        self._bank_rad = np.zeros(n)
        self._roll_rate_rad_s = np.zeros(n)
        self._climb_m_s = np.zeros(n)
        self._turn_rate_rad_s = np.zeros(n)
        self._cmd_airspeed_m_s = self._tas_m_s.copy()
        self._cmd_alt_m = self._alt_m.copy()
        self._cmd_bank_rad = np.full(n, np.nan)
        self._cmd_turn_rad_s = np.zeros(n)
        self._airspeed_tau_s = airspeed_tau_s
        self._bank_tau_s = bank_tau_s
        self._alt_gain_1_s = altitude_gain_1_s
        self._time_s = 0.0
        self.commands_received = 0

    @property
    def size(self) -> int:
        """Number of aircraft."""
        return int(self._north_m.shape[0])

    @property
    def time_s(self) -> float:
        """Simulated time, s."""
        return self._time_s

    def set_command(self, index: int, command: AutopilotCommand) -> None:
        """Command aircraft ``index`` (0-based)."""
        if not 0 <= index < self.size:
            raise VehicleInterfaceError(f"aircraft index {index} outside 0..{self.size - 1}")
        self.commands_received += 1
        self._cmd_airspeed_m_s[index] = command.airspeed_m_s
        self._cmd_alt_m[index] = command.altitude_msl_m
        if command.bank_rad is not None:
            self._cmd_bank_rad[index] = command.bank_rad
            self._cmd_turn_rad_s[index] = np.nan
        else:
            self._cmd_bank_rad[index] = np.nan
            self._cmd_turn_rad_s[index] = command.turn_rate_ned_rad_s

    def step(self, dt_s: float) -> None:
        """Advance all aircraft by ``dt_s`` s (explicit Euler on the lags, exact enough)."""
        env = self.envelope
        v_cmd = np.clip(self._cmd_airspeed_m_s, env.v_min_m_s, env.v_max_m_s)
        self._tas_m_s += (v_cmd - self._tas_m_s) * min(1.0, dt_s / self._airspeed_tau_s)
        turn_bank = np.arctan(
            self._tas_m_s * np.nan_to_num(self._cmd_turn_rad_s) / STANDARD_GRAVITY_M_S2
        )
        bank_cmd = np.where(np.isnan(self._cmd_bank_rad), turn_bank, self._cmd_bank_rad)
        bank_cmd = np.clip(bank_cmd, -env.bank_limit_rad, env.bank_limit_rad)
        new_bank = self._bank_rad + (bank_cmd - self._bank_rad) * min(1.0, dt_s / self._bank_tau_s)
        self._roll_rate_rad_s = (new_bank - self._bank_rad) / dt_s
        self._bank_rad = new_bank
        self._turn_rate_rad_s = np.clip(
            STANDARD_GRAVITY_M_S2 * np.tan(self._bank_rad) / self._tas_m_s,
            -env.omega_max_rad_s,
            env.omega_max_rad_s,
        )
        self._heading_rad = (self._heading_rad + self._turn_rate_rad_s * dt_s) % (2.0 * math.pi)
        climb_cmd = np.clip(
            self._alt_gain_1_s * (self._cmd_alt_m - self._alt_m),
            -env.climb_max_m_s,
            env.climb_max_m_s,
        )
        self._climb_m_s += (climb_cmd - self._climb_m_s) * min(1.0, dt_s / 1.0)
        self._alt_m += self._climb_m_s * dt_s
        horizontal_m_s = np.sqrt(np.maximum(self._tas_m_s**2 - self._climb_m_s**2, 0.0))
        self._north_m += horizontal_m_s * np.cos(self._heading_rad) * dt_s
        self._east_m += horizontal_m_s * np.sin(self._heading_rad) * dt_s
        self._time_s += dt_s

    def state(self) -> StandInFleetState:
        """Snapshot of all aircraft."""
        lat, lon = ned_offset_to_geodetic_flat_rad(
            self._north_m,  # type: ignore[arg-type]  # works elementwise on arrays
            self._east_m,  # type: ignore[arg-type]
            self._origin[0],
            self._origin[1],
        )
        horizontal_m_s = np.sqrt(np.maximum(self._tas_m_s**2 - self._climb_m_s**2, 0.0))
        velocity = np.stack(
            [
                horizontal_m_s * np.cos(self._heading_rad),
                horizontal_m_s * np.sin(self._heading_rad),
                -self._climb_m_s,
            ],
            axis=1,
        )
        pitch = np.arcsin(np.clip(self._climb_m_s / self._tas_m_s, -1.0, 1.0))
        attitude = np.stack([self._bank_rad, pitch, self._heading_rad], axis=1)
        rates = np.stack(
            [
                self._roll_rate_rad_s,
                self._turn_rate_rad_s * np.sin(self._bank_rad),
                self._turn_rate_rad_s * np.cos(self._bank_rad),
            ],
            axis=1,
        )
        throttle = np.clip(0.45 + 0.02 * (self._tas_m_s - 20.0) + 0.05 * self._climb_m_s, 0, 1)
        return StandInFleetState(
            latitude_rad=np.asarray(lat, dtype=float),
            longitude_rad=np.asarray(lon, dtype=float),
            altitude_msl_m=self._alt_m.copy(),
            velocity_ned_m_s=velocity,
            attitude_rad=attitude,
            body_rates_rad_s=rates,
            airspeed_m_s=self._tas_m_s.copy(),
            groundspeed_m_s=horizontal_m_s,
            throttle=throttle,
        )

    @property
    def turn_rate_ned_rad_s(self) -> FloatArray:
        """(n,) current heading rate, rad/s (for tests)."""
        return self._turn_rate_rad_s.copy()


def line_abreast(
    n: int,
    spacing_m: float = 60.0,
    origin_latitude_rad: float = math.radians(-35.363261),
    origin_longitude_rad: float = math.radians(149.165230),
    altitude_msl_m: float = 700.0,
    heading_rad: float = 0.0,
    airspeed_m_s: float = 20.0,
) -> StandInFleet:
    """n stand-in aircraft side by side (east of each other), all on one heading."""
    east = np.arange(n, dtype=float) * spacing_m
    return StandInFleet(
        origin_latitude_rad,
        origin_longitude_rad,
        north_m=np.zeros(n),
        east_m=east,
        altitude_msl_m=np.full(n, altitude_msl_m),
        heading_rad=np.full(n, heading_rad),
        airspeed_m_s=np.full(n, airspeed_m_s),
    )

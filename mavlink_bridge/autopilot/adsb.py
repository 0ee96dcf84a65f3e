"""ADS-B-in: reports of the other aircraft of the simulation as ADSB_VEHICLE.

This is the neighbour sensing that needs no communication between the UAVs: each
endpoint tells its own ground station (or guidance node) where the others are, as an
ADS-B receiver on board would. Targets within ``radius_m`` (horizontal), nearest first
and at most ``max_targets`` of them, are each reported at ``rate_hz`` of simulated time.
A report carries the target's state at the tick it is sent (no latency model); a
target's own endpoint never reports it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance import frames
from mavlink_bridge.autopilot.vehicle import VehicleState
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.codec import pack_payload
from mavlink_bridge.wire.messages import icao_address

EMITTER_TYPE_UAV = mavlink.ADSB_EMITTER_TYPE_UAV
REPORT_FLAGS = (
    mavlink.ADSB_FLAGS_VALID_COORDS
    | mavlink.ADSB_FLAGS_VALID_ALTITUDE
    | mavlink.ADSB_FLAGS_VALID_HEADING
    | mavlink.ADSB_FLAGS_VALID_VELOCITY
    | mavlink.ADSB_FLAGS_VALID_CALLSIGN
    | mavlink.ADSB_FLAGS_SIMULATED
)


class AdsbConfigError(MavlinkBridgeError, ValueError):
    """An ADS-B setting is out of range."""


@dataclass(frozen=True)
class AdsbConfig:
    """ADS-B-in settings of one endpoint."""

    enabled: bool = True
    """Whether to report traffic at all."""
    radius_m: float = 3000.0
    """Initial ADSB_LIST_RADIUS: horizontal range of reported traffic, m."""
    rate_hz: float = 1.0
    """Initial ADSB_RATE_HZ: reports per second per target. The default is ArduPilot's: it
    sends each target at most about once a second (../shared/reference: the node predicts
    each neighbour between reports)."""
    position_noise_m: float = 0.0
    """Standard deviation of the horizontal position noise of each report, m (per axis)."""
    altitude_noise_m: float = 0.0
    """Standard deviation of the altitude noise of each report, m."""

    def __post_init__(self) -> None:
        if not self.radius_m >= 0 or not self.rate_hz > 0:
            raise AdsbConfigError(f"need radius_m >= 0 and rate_hz > 0, got {self}")
        if not self.position_noise_m >= 0 or not self.altitude_noise_m >= 0:
            raise AdsbConfigError(f"noise standard deviations must be >= 0, got {self}")


@dataclass(frozen=True)
class TrafficTarget:
    """Another aircraft of the simulation, as an ADS-B receiver would see it."""

    system_id: int
    state: VehicleState


AdsbReport = tuple[int, int, int, int, int, int, int, int, bytes, int, int, int, int]
"""Arguments of ``MAVLink.adsb_vehicle_encode`` in order."""


class Traffic:
    """Every aircraft of the simulation at one instant, as the ADS-B receivers see it.

    Built once per step and shared by every endpoint (system id = index + 1): the ranges
    from one receiver to every target are one vectorised computation, and each target's
    noise-free report is built and packed once, not once per receiver.
    """

    def __init__(self, states: Sequence[VehicleState]) -> None:
        self.targets = tuple(TrafficTarget(i + 1, s) for i, s in enumerate(states))
        self._latitude_rad = np.array([s.latitude_rad for s in states], dtype=float)
        self._longitude_rad = np.array([s.longitude_rad for s in states], dtype=float)
        self._payloads: list[bytes | None] = [None] * len(states)

    def __len__(self) -> int:
        return len(self.targets)

    def ranges_m(self, own: VehicleState) -> np.ndarray:
        """Flat-earth horizontal distance from ``own`` to every target, m (as
        :func:`guidance.frames.horizontal_distance_flat_m`, vectorised)."""
        north_m = (self._latitude_rad - own.latitude_rad) * frames.WGS84_A_M
        wrapped = (self._longitude_rad - own.longitude_rad + math.pi) % (2.0 * math.pi) - math.pi
        east_m = wrapped * frames.WGS84_A_M * math.cos(own.latitude_rad)
        return np.hypot(north_m, east_m)

    def payload(self, index: int) -> bytes:
        """The packed ADSB_VEHICLE payload of target ``index`` without noise (built once)."""
        payload = self._payloads[index]
        if payload is None:
            report = target_report(self.targets[index].state, self.targets[index].system_id)
            payload = pack_payload(mavlink.MAVLink_adsb_vehicle_message(*report))
            self._payloads[index] = payload
        return payload


class AdsbTraffic:
    """Schedules ADSB_VEHICLE reports per target in simulated time."""

    def __init__(self, config: AdsbConfig, rng: np.random.Generator | None) -> None:
        if (config.position_noise_m > 0 or config.altitude_noise_m > 0) and rng is None:
            raise AdsbConfigError("ADS-B position noise needs a numpy Generator (rng)")
        self._config = config
        self._rng = rng
        self._next_cycle_s = -math.inf

    @property
    def noisy(self) -> bool:
        """Whether each report draws its own noise (then it is built per receiver)."""
        return self._rng is not None and (
            self._config.position_noise_m > 0 or self._config.altitude_noise_m > 0
        )

    def due_targets(
        self,
        now_s: float,
        own_system_id: int,
        own: VehicleState,
        traffic: Traffic,
        radius_m: float,
        rate_hz: float,
        max_targets: int,
    ) -> list[int]:
        """Indices in ``traffic`` of the targets to report at ``now_s``, nearest first:
        every listed target once per 1/rate_hz.

        Like a receiver's update cycle, the traffic list (range and nearest
        ``max_targets``) is rebuilt once per cycle, so each target is reported at
        ``rate_hz`` and the n^2 range checks run at that rate, not at the tick rate.
        """
        if not self._config.enabled or not len(traffic) or now_s < self._next_cycle_s:
            return []
        interval_s = 1.0 / rate_hz
        next_s = self._next_cycle_s + interval_s
        self._next_cycle_s = next_s if next_s > now_s else now_s + interval_s
        ranges_m = traffic.ranges_m(own)
        in_range = ranges_m <= radius_m
        if 1 <= own_system_id <= len(traffic):
            in_range[own_system_id - 1] = False
        indices = np.flatnonzero(in_range)
        nearest = indices[np.argsort(ranges_m[indices], kind="stable")]
        return nearest[:max_targets].tolist()

    def report(self, target: TrafficTarget) -> AdsbReport:
        """The report of ``target``, with this receiver's noise when it has any."""
        s = target.state
        if not self.noisy:
            return target_report(s, target.system_id)
        latitude_rad, longitude_rad, altitude_m = s.latitude_rad, s.longitude_rad, s.altitude_msl_m
        assert self._rng is not None
        if self._config.position_noise_m > 0:
            north_m, east_m = self._rng.normal(0.0, self._config.position_noise_m, 2)
            latitude_rad, longitude_rad = frames.ned_offset_to_geodetic_flat_rad(
                float(north_m), float(east_m), latitude_rad, longitude_rad
            )
        if self._config.altitude_noise_m > 0:
            altitude_m += float(self._rng.normal(0.0, self._config.altitude_noise_m))
        return target_report(s, target.system_id, latitude_rad, longitude_rad, altitude_m)


def target_report(
    state: VehicleState,
    system_id: int,
    latitude_rad: float | None = None,
    longitude_rad: float | None = None,
    altitude_m: float | None = None,
) -> AdsbReport:
    """The ADSB_VEHICLE arguments of the aircraft ``system_id`` in ``state``; the position
    given overrides the state's (a noisy report)."""
    s = state
    horizontal_m_s = math.hypot(s.velocity_ned_m_s[0], s.velocity_ned_m_s[1])
    return (
        icao_address(system_id),
        units.rad_to_degE7(s.latitude_rad if latitude_rad is None else latitude_rad),
        units.rad_to_degE7(s.longitude_rad if longitude_rad is None else longitude_rad),
        mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
        units.m_to_mm(s.altitude_msl_m if altitude_m is None else altitude_m),
        units.heading_rad_to_cdeg(s.course_rad),
        units.m_s_to_cm_s_uint16(horizontal_m_s),
        units.m_s_to_cm_s_int16(s.climb_rate_m_s),
        f"UAV{system_id:03d}".encode("ascii"),
        EMITTER_TYPE_UAV,
        0,
        REPORT_FLAGS,
        0,
    )

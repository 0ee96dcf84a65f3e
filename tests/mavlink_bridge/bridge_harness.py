"""Sans-I/O test harness: a stand-in fleet, its endpoints, and a fake ground station.

Everything runs on the simulated clock; no sockets. The fleet is the kinematic
STAND-IN (mavlink_bridge.autopilot.standin_fleet), not the JSBSim fleet.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.autopilot.adsb import AdsbConfig, Traffic
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint, EndpointConfig
from mavlink_bridge.autopilot.standin_fleet import StandInFleet, line_abreast
from mavlink_bridge.autopilot.vehicle import AutopilotCommand, VehicleState, aircraft_states
from mavlink_bridge.wire.signing import SigningConfig

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER


@dataclass
class Harness:
    """n stand-in aircraft, each behind an endpoint, stepped at ``step_s``."""

    fleet: StandInFleet
    endpoints: list[AutopilotEndpoint]
    step_s: float = 0.02
    gcs: mavlink.MAVLink = field(
        default_factory=lambda: mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
    )
    rx: mavlink.MAVLink = field(
        default_factory=lambda: mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
    )
    received: list[list[mavlink.MAVLink_message]] = field(default_factory=list)
    applied: list[AutopilotCommand | None] = field(default_factory=list)

    @property
    def now_s(self) -> float:
        return self.fleet.time_s

    def states(self) -> list[VehicleState]:
        return aircraft_states(self.fleet.state())

    def decode(self, packets: Iterable[bytes]) -> list[mavlink.MAVLink_message]:
        return [self.rx.decode(bytearray(p)) for p in packets]

    def send_raw(self, data: bytes, index: int = 0) -> list[mavlink.MAVLink_message]:
        replies = self.decode(self.endpoints[index].receive_datagram(data, self.now_s))
        self.received[index].extend(replies)
        return replies

    def send(
        self, message: mavlink.MAVLink_message, index: int = 0
    ) -> list[mavlink.MAVLink_message]:
        data = message.pack(self.gcs)
        self.gcs.seq = (self.gcs.seq + 1) % 256
        return self.send_raw(data, index)

    def command_long(
        self, command: int, *params: float, index: int = 0, target_system: int | None = None
    ) -> mavlink.MAVLink_command_ack_message:
        padded = list(params) + [0.0] * (7 - len(params))
        target = index + 1 if target_system is None else target_system
        replies = self.send(self.gcs.command_long_encode(target, 1, command, 0, *padded), index)
        return _only_ack(replies, command)

    def command_int(
        self,
        command: int,
        params: tuple[float, float, float, float] = (0, 0, 0, 0),
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        frame: int = mavlink.MAV_FRAME_GLOBAL,
        index: int = 0,
    ) -> mavlink.MAVLink_command_ack_message:
        message = self.gcs.command_int_encode(index + 1, 1, frame, command, 0, 0, *params, x, y, z)
        return _only_ack(self.send(message, index), command)

    def set_mode(self, mode: int, index: int = 0) -> int:
        ack = self.command_long(
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            mode,
            index=index,
        )
        return int(ack.result)

    def bank(self, bank_rad: float, index: int = 0) -> None:
        q = [math.cos(bank_rad / 2), math.sin(bank_rad / 2), 0.0, 0.0]
        self.send(self.gcs.set_attitude_target_encode(0, index + 1, 1, 198, q, 0, 0, 0, 0), index)

    def velocity_yaw_rate(
        self, velocity_ned_m_s: tuple[float, float, float], yaw_rate_rad_s: float, index: int = 0
    ) -> None:
        mask = 1 | 2 | 4 | 64 | 128 | 256 | 1024
        self.send(
            self.gcs.set_position_target_local_ned_encode(
                0,
                index + 1,
                1,
                mavlink.MAV_FRAME_LOCAL_NED,
                mask,
                0,
                0,
                0,
                *velocity_ned_m_s,
                0,
                0,
                0,
                0,
                yaw_rate_rad_s,
            ),
            index,
        )

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            for i, endpoint in enumerate(self.endpoints):
                command = endpoint.command(self.now_s)
                if command != self.applied[i]:
                    self.fleet.set_command(i, command)
                    self.applied[i] = command
            self.fleet.step(self.step_s)
            states = self.states()
            traffic = Traffic(states)
            for i, endpoint in enumerate(self.endpoints):
                self.received[i].extend(self.decode(endpoint.tick(self.now_s, states[i], traffic)))

    def run_for(self, duration_s: float, every_step: object = None) -> None:
        steps = round(duration_s / self.step_s)
        for _ in range(steps):
            if callable(every_step):
                every_step()
            self.step()

    def messages(self, type_name: str, index: int = 0) -> list[mavlink.MAVLink_message]:
        return [m for m in self.received[index] if m.get_type() == type_name]

    def clear(self) -> None:
        for r in self.received:
            r.clear()


def _only_ack(
    replies: list[mavlink.MAVLink_message], command: int
) -> mavlink.MAVLink_command_ack_message:
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    if len(acks) != 1 or acks[0].command != command:
        raise AssertionError(f"expected one COMMAND_ACK for {command}, got {replies}")
    return acks[0]


def make_harness(
    n: int = 1,
    spacing_m: float = 100.0,
    adsb: AdsbConfig | None = None,
    signing: SigningConfig | None = None,
    rng: np.random.Generator | None = None,
    start_armed: bool = True,
) -> Harness:
    fleet = line_abreast(n, spacing_m=spacing_m)
    env = fleet.envelope
    states = aircraft_states(fleet.state())
    endpoints = [
        AutopilotEndpoint(
            EndpointConfig(
                system_id=i + 1,
                v_min_m_s=env.v_min_m_s,
                v_max_m_s=env.v_max_m_s,
                omega_max_rad_s=env.omega_max_rad_s,
                bank_limit_rad=env.bank_limit_rad,
                adsb=adsb or AdsbConfig(),
                signing=signing,
                start_armed=start_armed,
            ),
            states[i],
            fleet.time_s,
            rng,
        )
        for i in range(n)
    ]
    return Harness(fleet, endpoints, received=[[] for _ in range(n)], applied=[None] * n)

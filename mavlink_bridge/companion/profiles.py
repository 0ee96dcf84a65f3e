"""Autopilot profiles: how a guidance decision (v, omega) reaches an autopilot.

Each profile is sans-I/O: given the decision and what is known of the vehicle it builds
MAVLink messages (not yet packed) and it reads the COMMAND_ACKs that concern it.

- ``ardupilot`` (ArduPlane GUIDED): roll-only SET_ATTITUDE_TARGET (type_mask 198) with
  the bank phi = atan(V omega / g) clipped to the vehicle's roll limit, every decision
  (>= 10 Hz); MAV_CMD_GUIDED_CHANGE_SPEED only when the speed command has moved by more
  than a threshold, its ACK checked (resent until ACCEPTED). V is the measured airspeed
  when known (a coordinated turn at bank phi turns at g tan(phi) / V_air), else v.
- ``velocity``: SET_POSITION_TARGET_LOCAL_NED with velocity (v along the heading) and
  yaw rate, the direct form of the design card (the SITL endpoint flies it; ArduPlane
  itself uses only the altitude of that message).
- ``px4`` (PX4 fixed-wing OFFBOARD): SET_POSITION_TARGET_LOCAL_NED with position (one
  period ahead along the heading), velocity and the normal acceleration v omega (the path
  tangent with curvature omega / v), streamed before the switch to OFFBOARD. UNTESTED
  against PX4: only the messages' content is tested here.

Sign conventions: the decision's omega is the paper's (ENU, positive counter-clockwise,
a left turn); MAVLink's yaw rate and roll are NED (positive right), so both flip sign.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.node import Decision
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.ardupilot import (
    MAV_CMD_GUIDED_CHANGE_SPEED,
    ROLL_ONLY_TYPE_MASK,
    VELOCITY_YAW_RATE_TYPE_MASK,
)
from mavlink_bridge.wire.modes import PlaneMode

logger = logging.getLogger(__name__)

ProfileName = Literal["ardupilot", "velocity", "px4"]
PROFILES: tuple[ProfileName, ...] = ("ardupilot", "velocity", "px4")
STANDARD_GRAVITY_M_S2 = 9.80665
POSITION_VELOCITY_ACCEL_TYPE_MASK = 1024 | 2048
"""SET_POSITION_TARGET_LOCAL_NED: position, velocity and acceleration used, yaw ignored."""
PX4_MAIN_MODE_OFFBOARD = 6
"""PX4 custom main mode of OFFBOARD (custom_mode bits 16..23)."""
VELOCITY_MARGIN_M_S = 0.01
"""A velocity setpoint's speed stays this far inside the airspeed limits: its float32
components could otherwise put |v| a hair outside them, and the autopilot drops it."""
ACK_TIMEOUT_S = 1.0
"""A command with no COMMAND_ACK after this long (autopilot clock) is sent again, s."""


DEFAULT_SPEED_THRESHOLD_M_S = 0.1
"""Speed change that triggers a new GUIDED_CHANGE_SPEED, m/s. The threshold is a deadband
on the law's speed: with the J3Cub gains a 0.5 m/s band let along-track errors of metres
stand (the fixed-scale triangle hovered at 1-1.3 % formation error and 3-4 % edge error
over MAVLink); 0.1 m/s is still at most a few commands a second while converging."""


class ProfileError(MavlinkBridgeError, ValueError):
    """A profile setting is out of range, or an unknown profile was named."""


@dataclass(frozen=True)
class VehicleLimits:
    """What the profile knows of the vehicle (from its parameters, or the mission)."""

    roll_limit_rad: float
    """Largest bank the autopilot accepts, rad (ArduPlane ROLL_LIMIT_DEG)."""
    airspeed_min_m_s: float
    """AIRSPEED_MIN, m/s."""
    airspeed_max_m_s: float
    """AIRSPEED_MAX, m/s."""


@dataclass(frozen=True)
class VehicleView:
    """The latest telemetry a profile may use besides the decision."""

    airspeed_m_s: float | None
    """Measured airspeed (VFR_HUD), m/s; None when not reported."""
    local_ned_m: tuple[float, float, float] | None
    """LOCAL_POSITION_NED x, y, z, m; None when not reported."""


def set_mode_command(encoder: mavlink.MAVLink, target_system: int, profile: ProfileName) -> Message:
    """The DO_SET_MODE command that engages ``profile``'s mode (GUIDED or OFFBOARD)."""
    if profile == "px4":
        return encoder.command_long_encode(
            target_system,
            mavlink.MAV_COMP_ID_AUTOPILOT1,
            mavlink.MAV_CMD_DO_SET_MODE,
            0,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            PX4_MAIN_MODE_OFFBOARD,
            0,
            0,
            0,
            0,
            0,
        )
    return encoder.command_long_encode(
        target_system,
        mavlink.MAV_COMP_ID_AUTOPILOT1,
        mavlink.MAV_CMD_DO_SET_MODE,
        0,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        int(PlaneMode.GUIDED),
        0,
        0,
        0,
        0,
        0,
    )


def mode_engaged(custom_mode: int, profile: ProfileName) -> bool:
    """Whether a HEARTBEAT's custom_mode is the mode ``profile`` steers in."""
    if profile == "px4":
        return (custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD
    return custom_mode == int(PlaneMode.GUIDED)


def bank_for_turn_rad(speed_m_s: float, turn_rate_rad_s: float, roll_limit_rad: float) -> float:
    """NED bank (positive right) for an ENU turn rate (positive left), clipped to the limit."""
    phi = math.atan(speed_m_s * -turn_rate_rad_s / STANDARD_GRAVITY_M_S2)
    return max(-roll_limit_rad, min(roll_limit_rad, phi))


class SteeringProfile:
    """Builds the steering messages of one profile for one vehicle."""

    def __init__(
        self,
        name: ProfileName,
        target_system: int,
        limits: VehicleLimits,
        speed_threshold_m_s: float = DEFAULT_SPEED_THRESHOLD_M_S,
    ) -> None:
        """``speed_threshold_m_s``: change of the speed command that triggers a new
        MAV_CMD_GUIDED_CHANGE_SPEED (ardupilot), m/s."""
        if name not in PROFILES:
            raise ProfileError(f"unknown profile {name!r}; expected one of {list(PROFILES)}")
        if not speed_threshold_m_s >= 0:
            raise ProfileError(f"speed threshold must be >= 0, got {speed_threshold_m_s}")
        self.name: ProfileName = name
        self.target_system = target_system
        self.limits = limits
        self.speed_threshold_m_s = speed_threshold_m_s
        self._speed_acked_m_s: float | None = None
        self._speed_pending: tuple[float, float] | None = None
        """(speed, time sent) of a GUIDED_CHANGE_SPEED awaiting its ACK."""
        self._altitude_ned_m: float | None = None
        self.speed_commands_sent = 0
        self.speed_commands_refused = 0

    def mode_changed(self) -> None:
        """The autopilot (re)entered the steering mode: its speed target was reset."""
        self._speed_acked_m_s = None
        self._speed_pending = None

    def clip_speed(self, speed_m_s: float) -> float:
        """The speed command within the vehicle's airspeed limits, m/s."""
        return max(self.limits.airspeed_min_m_s, min(self.limits.airspeed_max_m_s, speed_m_s))

    def steer(
        self, encoder: mavlink.MAVLink, decision: Decision, view: VehicleView, now_s: float
    ) -> list[Message]:
        """Messages for one steering decision (nothing for a STOP decision)."""
        if not decision.steering or decision.own is None:
            return []
        if self.name == "ardupilot":
            return self._ardupilot(encoder, decision, view, now_s)
        if self.name == "velocity":
            return [self._velocity(encoder, decision)]
        return [self._px4(encoder, decision, view)]

    def on_ack(self, ack: Message, now_s: float) -> None:
        """Read a COMMAND_ACK (only GUIDED_CHANGE_SPEED's concern the profile)."""
        if ack.command != MAV_CMD_GUIDED_CHANGE_SPEED or self._speed_pending is None:
            return
        speed, _ = self._speed_pending
        self._speed_pending = None
        if ack.result == mavlink.MAV_RESULT_ACCEPTED:
            self._speed_acked_m_s = speed
        else:
            self.speed_commands_refused += 1
            logger.warning(
                "sysid %d: GUIDED_CHANGE_SPEED %.1f m/s refused (result %d)",
                self.target_system,
                speed,
                ack.result,
            )

    def _ardupilot(
        self, encoder: mavlink.MAVLink, decision: Decision, view: VehicleView, now_s: float
    ) -> list[Message]:
        out: list[Message] = []
        speed = self.clip_speed(decision.speed_m_s)
        airspeed = view.airspeed_m_s if view.airspeed_m_s and view.airspeed_m_s > 1.0 else speed
        phi = bank_for_turn_rad(airspeed, decision.turn_rate_rad_s, self.limits.roll_limit_rad)
        q = units.euler_to_quaternion(phi, 0.0, 0.0)
        out.append(
            encoder.set_attitude_target_encode(
                units.s_to_ms(now_s),
                self.target_system,
                mavlink.MAV_COMP_ID_AUTOPILOT1,
                ROLL_ONLY_TYPE_MASK,
                list(q),
                0.0,
                0.0,
                0.0,
                0.0,
            )
        )
        pending = self._speed_pending
        if pending is not None and now_s - pending[1] > ACK_TIMEOUT_S:
            logger.warning(
                "sysid %d: no ACK for GUIDED_CHANGE_SPEED %.1f m/s; sending again",
                self.target_system,
                pending[0],
            )
            self._speed_pending = pending = None
        if pending is None and (
            self._speed_acked_m_s is None
            or abs(speed - self._speed_acked_m_s) > self.speed_threshold_m_s
        ):
            out.append(
                encoder.command_long_encode(
                    self.target_system,
                    mavlink.MAV_COMP_ID_AUTOPILOT1,
                    MAV_CMD_GUIDED_CHANGE_SPEED,
                    0,
                    0,  # airspeed
                    speed,
                    0,  # immediate
                    0,
                    0,
                    0,
                    0,
                )
            )
            self._speed_pending = (speed, now_s)
            self.speed_commands_sent += 1
        return out

    def _velocity(self, encoder: mavlink.MAVLink, decision: Decision) -> Message:
        assert decision.own is not None  # checked by steer()
        speed = max(
            self.limits.airspeed_min_m_s + VELOCITY_MARGIN_M_S,
            min(self.limits.airspeed_max_m_s - VELOCITY_MARGIN_M_S, decision.speed_m_s),
        )
        psi = decision.own.heading_rad
        return encoder.set_position_target_local_ned_encode(
            units.s_to_ms(decision.time_s),
            self.target_system,
            mavlink.MAV_COMP_ID_AUTOPILOT1,
            mavlink.MAV_FRAME_LOCAL_NED,
            VELOCITY_YAW_RATE_TYPE_MASK,
            0.0,
            0.0,
            0.0,
            speed * math.cos(psi),
            speed * math.sin(psi),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            -decision.turn_rate_rad_s,
        )

    def _px4(self, encoder: mavlink.MAVLink, decision: Decision, view: VehicleView) -> Message:
        assert decision.own is not None  # checked by steer()
        v = decision.speed_m_s
        omega = decision.turn_rate_rad_s
        psi = decision.own.heading_rad
        north_dir, east_dir = math.cos(psi), math.sin(psi)
        x, y, z = view.local_ned_m if view.local_ned_m is not None else (0.0, 0.0, 0.0)
        if self._altitude_ned_m is None:
            self._altitude_ned_m = z  # hold the altitude at which guidance took over
        lookahead_s = 1.0
        a_normal = v * omega  # towards the left of the velocity for omega > 0
        return encoder.set_position_target_local_ned_encode(
            units.s_to_ms(decision.time_s),
            self.target_system,
            mavlink.MAV_COMP_ID_AUTOPILOT1,
            mavlink.MAV_FRAME_LOCAL_NED,
            POSITION_VELOCITY_ACCEL_TYPE_MASK,
            x + v * lookahead_s * north_dir,
            y + v * lookahead_s * east_dir,
            self._altitude_ned_m,
            v * north_dir,
            v * east_dir,
            0.0,
            a_normal * east_dir,  # left of (n, e) is (e, -n)
            -a_normal * north_dir,
            0.0,
            0.0,
            0.0,
        )

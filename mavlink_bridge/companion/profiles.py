"""Autopilot profiles: how a guidance decision (v, omega) reaches an autopilot.

Each profile is sans-I/O: given the decision and what is known of the vehicle it builds
MAVLink messages (not yet packed) and it reads the COMMAND_ACKs that concern it.

- ``ardupilot`` (ArduPlane GUIDED): roll-only SET_ATTITUDE_TARGET (type_mask 198) with
  the bank phi = atan(V omega / g) clipped to the vehicle's roll limit, every decision
  (>= 10 Hz); MAV_CMD_GUIDED_CHANGE_SPEED only when the speed command has moved by more
  than a threshold, its ACK checked (resent until ACCEPTED). V is the measured airspeed
  when known (a coordinated turn at bank phi turns at g tan(phi) / V_air), else v.
  While it steers it also keeps the GUIDED destination a short way ahead along p
  (:class:`RepositionSettings`): ArduPlane flies to that destination and circles it
  when the forced roll lapses (3 s after the last attitude target), so a node that
  stops leaves its aircraft circling near where it was, not flying back to where
  GUIDED was engaged. With an altitude layer it sends MAV_CMD_GUIDED_CHANGE_ALTITUDE
  (COMMAND_INT, MAV_FRAME_GLOBAL: z above mean sea level, param3 = 0) once when steering
  starts (every mode change resets ArduPlane's altitude target) and again until it is
  ACCEPTED, and keeps the DO_REPOSITION destination at the layer.
- ``velocity``: SET_POSITION_TARGET_LOCAL_NED with velocity (v along the heading) and
  yaw rate, the direct form of the design card (the SITL endpoint flies it; ArduPlane
  itself uses only the altitude of that message).
- ``px4`` (PX4 fixed-wing OFFBOARD, read from PX4 main 752ecd3d1b, see docs/node.md):
  SET_POSITION_TARGET_LOCAL_NED with position (one period ahead along the ground course),
  velocity and normal acceleration (type_mask 3072), streamed before the switch to
  OFFBOARD. PX4 makes a path of it: tangent = the velocity's direction, curvature
  1 / loiter_radius with ``direction = -v x a`` (FixedWingModeManager.cpp): positive
  curvature is clockwise, so a left (counter-clockwise) turn needs the acceleration to
  the *right* of the velocity. The velocity's magnitude is the measured ground speed
  V_g and |a| = V_g |omega|: PX4's curvature is then omega / V_g, and NPFG's curvature
  feed-forward turns at V_g x curvature = omega. PX4 ignores the speed of offboard
  setpoints (``cruising_speed = NAN; // ignored``) and DO_CHANGE_SPEED in OFFBOARD, and
  TECS flies FW_AIRSPD_TRIM: the speed command is sent as PARAM_SET FW_AIRSPD_TRIM when
  it has moved by more than the threshold, at most every PX4_SPEED_PERIOD_S (2.5 s: each
  write is a parameter save, and a write during a save can hang PX4 SITL), checked by the
  PARAM_VALUE echo (resent, a period later, after 1 s without it). When the
  node stops, FW_AIRSPD_TRIM is set back to its value at start-up
  (:meth:`SteeringProfile.restore_speed`), checked by the echo as well.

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

from guidance.frames import (
    bank_for_turn_rad,
    enu_to_ned_turn_rate_rad_s,
    ned_offset_to_geodetic_flat_rad,
)
from guidance.node import Decision
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.ardupilot import (
    MAV_CMD_GUIDED_CHANGE_ALTITUDE,
    MAV_CMD_GUIDED_CHANGE_SPEED,
    ROLL_ONLY_TYPE_MASK,
    VELOCITY_YAW_RATE_TYPE_MASK,
)
from mavlink_bridge.wire.modes import PlaneMode, Px4MainMode, px4_main_mode, px4_mode_name

logger = logging.getLogger(__name__)

ProfileName = Literal["ardupilot", "velocity", "px4"]
PROFILES: tuple[ProfileName, ...] = ("ardupilot", "velocity", "px4")
POSITION_VELOCITY_ACCEL_TYPE_MASK = 1024 | 2048
"""SET_POSITION_TARGET_LOCAL_NED: position, velocity and acceleration used, yaw ignored."""
PX4_MAIN_MODE_OFFBOARD = int(Px4MainMode.OFFBOARD)
"""PX4 custom main mode of OFFBOARD (custom_mode bits 16..23)."""
PX4_ROLL_LIMIT_PARAM = "FW_R_LIM"
"""PX4's roll limit, deg."""
PX4_AIRSPEED_PARAMS = ("FW_AIRSPD_MIN", "FW_AIRSPD_TRIM", "FW_AIRSPD_MAX")
"""PX4's airspeed limits and trim (the airspeed TECS flies in OFFBOARD), m/s."""
PX4_SPEED_PARAM = "FW_AIRSPD_TRIM"
"""The parameter the px4 profile writes to command the airspeed."""
PX4_SPEED_PERIOD_S = 2.5
"""Shortest time between two FW_AIRSPD_TRIM writes (autopilot clock), s, resends and the
restore at exit included. Each write is a parameter_update for every PX4 module and a
save of the parameters, 300 ms after the write when the last save is over 2 s old, else
2 s after the last save (autosave.cpp 55-70). The save exports the file and verifies it
against the live values (parameters.cpp 812-835): a write landing in between fails the
verification, and the retry's px4_usleep under SITL's lockstep scheduler hung a real PX4
SITL instance for good (docs/node.md, "Flown against real PX4"). Writes 2.5 s apart make
each save fall 300 ms after its write and 2.2 s before the next one."""
VELOCITY_MARGIN_M_S = 0.01
"""A velocity setpoint's speed stays this far inside the airspeed limits: its float32
components could otherwise put |v| a hair outside them, and the autopilot drops it."""
MIN_GROUND_SPEED_M_S = 1.0
"""px4: below this ground speed the commanded speed scales the setpoint velocity, m/s."""
ACK_TIMEOUT_S = 1.0
"""A command with no COMMAND_ACK after this long (autopilot clock) is sent again, s."""


DEFAULT_SPEED_THRESHOLD_M_S = 0.1
"""Speed change that triggers a new GUIDED_CHANGE_SPEED, m/s. The threshold is a deadband
on the law's speed: with the J3Cub gains a 0.5 m/s band let along-track errors of metres
stand (the fixed-scale triangle hovered at 1-1.3 % formation error and 3-4 % edge error
over MAVLink); 0.1 m/s is still at most a few commands a second while converging."""


DEFAULT_REPOSITION_PERIOD_S = 2.0
"""How often (autopilot clock) the GUIDED destination is moved ahead, s. With a lead of
period + ArduPlane's 3 s roll timeout, a lapse at any moment finds the destination
between 0 and one period's flight (2 s x 22 m/s = 44 m) ahead of the aircraft, well
inside the loiter circle; one COMMAND_INT every 2 s is a small load next to the 10 Hz
attitude targets."""
DEFAULT_REPOSITION_LEAD_S = 5.0
"""How far ahead along p the GUIDED destination is put, in seconds of flight at the
aircraft's ground speed (5 s = the 2 s period + the 3 s timeout: see above)."""
LOITER_RADIUS_MARGIN = 1.2
"""The loiter radius sent is the mission's smallest turn radius v_max / omega_max times
this, so that the circle is one the aircraft can fly at any speed the law commands."""
DO_REPOSITION_DEFAULT_SPEED = -1.0
"""param1 of MAV_CMD_DO_REPOSITION: -1 keeps the current speed (Plane ignores it)."""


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
class RepositionSettings:
    """ardupilot: how the GUIDED destination is kept ahead of the aircraft."""

    period_s: float = DEFAULT_REPOSITION_PERIOD_S
    """Time between two DO_REPOSITION commands, autopilot clock, s."""
    lead_s: float = DEFAULT_REPOSITION_LEAD_S
    """The destination is this many seconds of flight ahead along p, s."""
    radius_m: float = 100.0
    """Loiter radius sent in param3, m (the link uses the mission's limits)."""

    def __post_init__(self) -> None:
        if not (self.period_s > 0 and self.lead_s >= 0 and self.radius_m > 0):
            raise ProfileError(
                "reposition settings need period_s > 0, lead_s >= 0 and radius_m > 0, got "
                f"{self.period_s}, {self.lead_s}, {self.radius_m}"
            )


def loiter_radius_m(v_max_m_s: float, omega_max_rad_s: float) -> float:
    """The loiter radius for a mission's Dubins limits: its smallest turn radius with a
    margin, m."""
    return LOITER_RADIUS_MARGIN * v_max_m_s / omega_max_rad_s


def reposition_command(
    encoder: mavlink.MAVLink,
    target_system: int,
    latitude_rad: float,
    longitude_rad: float,
    altitude_msl_m: float,
    radius_m: float,
) -> Message:
    """MAV_CMD_DO_REPOSITION as COMMAND_INT (ArduPlane answers UNSUPPORTED to it as
    COMMAND_LONG): fly to (and circle clockwise) this point at this MSL altitude, without a
    mode change (no MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: outside GUIDED it FAILs)."""
    return encoder.command_int_encode(
        target_system,
        mavlink.MAV_COMP_ID_AUTOPILOT1,
        mavlink.MAV_FRAME_GLOBAL,  # z above mean sea level, as GLOBAL_POSITION_INT.alt
        mavlink.MAV_CMD_DO_REPOSITION,
        0,
        0,
        DO_REPOSITION_DEFAULT_SPEED,
        0,  # flags: never change the mode
        radius_m,
        0,  # clockwise
        units.rad_to_degE7(latitude_rad),
        units.rad_to_degE7(longitude_rad),
        altitude_msl_m,
    )


@dataclass(frozen=True)
class VehicleView:
    """The latest telemetry a profile may use besides the decision."""

    airspeed_m_s: float | None
    """Measured airspeed (VFR_HUD), m/s; None when not reported."""
    local_ned_m: tuple[float, float, float] | None
    """LOCAL_POSITION_NED x, y, z, m; None when not reported."""


def change_altitude_command(
    encoder: mavlink.MAVLink, target_system: int, altitude_msl_m: float
) -> Message:
    """MAV_CMD_GUIDED_CHANGE_ALTITUDE as COMMAND_INT in MAV_FRAME_GLOBAL (z above mean sea
    level, the frame of DO_REPOSITION's z), param3 = 0: a positive climb rate hardly moves
    ArduPlane and then overrides other altitude commands until the next mode change."""
    return encoder.command_int_encode(
        target_system,
        mavlink.MAV_COMP_ID_AUTOPILOT1,
        mavlink.MAV_FRAME_GLOBAL,
        MAV_CMD_GUIDED_CHANGE_ALTITUDE,
        0,
        0,
        0,
        0,
        0,  # param3: climb rate 0 = ArduPlane's own
        0,
        0,
        0,
        altitude_msl_m,
    )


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
        return px4_main_mode(custom_mode) == PX4_MAIN_MODE_OFFBOARD
    return custom_mode == int(PlaneMode.GUIDED)


def mode_name(custom_mode: int, profile: ProfileName) -> str:
    """A HEARTBEAT custom_mode by name (ArduPlane's modes, or PX4's main mode)."""
    if profile == "px4":
        return px4_mode_name(custom_mode)
    try:
        return PlaneMode(custom_mode).name
    except ValueError:
        return f"mode {custom_mode}"


def autopilot_name(autopilot: int) -> str:
    """A HEARTBEAT autopilot field by its MAV_AUTOPILOT name."""
    entry = mavlink.enums["MAV_AUTOPILOT"].get(autopilot)
    return f"{entry.name} ({autopilot})" if entry is not None else f"MAV_AUTOPILOT {autopilot}"


def autopilot_problem(profile: ProfileName, autopilot: int) -> str | None:
    """Why ``profile`` cannot steer the autopilot a HEARTBEAT names; None if it can.

    px4 steers PX4 only. velocity and ardupilot cannot fly PX4: PX4 ACKs ArduPlane's
    GUIDED (DO_SET_MODE 1, 15) as ACCEPTED without changing mode, and in OFFBOARD
    fixed-wing PX4 follows only a velocity's direction (no yaw rate, no speed). They steer
    what answers as ArduPilot (ArduPlane, or this project's SITL endpoint)."""
    name = autopilot_name(autopilot)
    if profile == "px4":
        if autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return None
        return f"the px4 profile steers PX4 only, but the HEARTBEAT names autopilot {name}" + (
            "; use --profile ardupilot" if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA else ""
        )
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return (
            f"the {profile} profile cannot fly PX4 (the HEARTBEAT names autopilot {name}): "
            "PX4 accepts ArduPlane's GUIDED (DO_SET_MODE 1, 15) without changing mode, and in "
            "OFFBOARD fixed-wing PX4 follows only a velocity's direction, not its yaw rate or "
            "speed; use --profile px4"
        )
    if autopilot != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return (
            f"the {profile} profile steers ArduPilot only, but the HEARTBEAT names autopilot {name}"
        )
    return None


def px4_limits_from_params(params: dict[str, float]) -> VehicleLimits | None:
    """PX4's limits from FW_R_LIM (deg) and FW_AIRSPD_MIN/MAX (m/s); None until all three
    (and FW_AIRSPD_TRIM, which the profile writes) have been reported."""
    names = (PX4_ROLL_LIMIT_PARAM, *PX4_AIRSPEED_PARAMS)
    if any(name not in params for name in names):
        return None
    return VehicleLimits(
        math.radians(params[PX4_ROLL_LIMIT_PARAM]),
        params["FW_AIRSPD_MIN"],
        params["FW_AIRSPD_MAX"],
    )


def px4_missing_params(params: dict[str, float]) -> list[str]:
    """The PX4 limit parameters not reported (yet)."""
    return [n for n in (PX4_ROLL_LIMIT_PARAM, *PX4_AIRSPEED_PARAMS) if n not in params]


def clipped_bank_for_omega_rad(
    speed_m_s: float, omega_enu_rad_s: float, roll_limit_rad: float
) -> float:
    """NED bank (positive right) for the law's ENU omega (positive left), clipped to the limit."""
    phi = float(bank_for_turn_rad(speed_m_s, enu_to_ned_turn_rate_rad_s(omega_enu_rad_s)))
    return max(-roll_limit_rad, min(roll_limit_rad, phi))


class SteeringProfile:
    """Builds the steering messages of one profile for one vehicle."""

    def __init__(
        self,
        name: ProfileName,
        target_system: int,
        limits: VehicleLimits,
        speed_threshold_m_s: float = DEFAULT_SPEED_THRESHOLD_M_S,
        reposition: RepositionSettings | None = None,
        altitude_msl_m: float | None = None,
        trim_at_start_m_s: float | None = None,
    ) -> None:
        """``speed_threshold_m_s``: change of the speed command that triggers a new
        MAV_CMD_GUIDED_CHANGE_SPEED (ardupilot), m/s. ``reposition``: keep the GUIDED
        destination ahead (ardupilot); None: never move it. ``altitude_msl_m``: the UAV's
        altitude layer, m above mean sea level (ardupilot: GUIDED_CHANGE_ALTITUDE); None:
        hold the altitude GUIDED was engaged at. ``trim_at_start_m_s``: px4, the
        FW_AIRSPD_TRIM PX4 reported before the profile wrote to it, m/s (set back by
        :meth:`restore_speed`); None: not known, nothing is set back."""
        if name not in PROFILES:
            raise ProfileError(f"unknown profile {name!r}; expected one of {list(PROFILES)}")
        if not speed_threshold_m_s >= 0:
            raise ProfileError(f"speed threshold must be >= 0, got {speed_threshold_m_s}")
        self.name: ProfileName = name
        self.target_system = target_system
        self.limits = limits
        self.speed_threshold_m_s = speed_threshold_m_s
        self.reposition = reposition if name == "ardupilot" else None
        self._next_reposition_s: float | None = None
        self._hold_altitude_msl_m: float | None = None
        self.reposition_commands_sent = 0
        self.reposition_commands_refused = 0
        self._speed_acked_m_s: float | None = None
        self._speed_pending: tuple[float, float] | None = None
        """(speed, time sent) of a GUIDED_CHANGE_SPEED awaiting its ACK."""
        self._altitude_ned_m: float | None = None
        self._next_px4_speed_s = -math.inf
        self.speed_commands_sent = 0
        self.speed_commands_refused = 0
        if altitude_msl_m is not None and not math.isfinite(altitude_msl_m):
            raise ProfileError(f"altitude layer must be finite, got {altitude_msl_m}")
        self.altitude_msl_m = altitude_msl_m if name == "ardupilot" else None
        self._altitude_acked = False
        self._altitude_sent_s: float | None = None
        """When the last GUIDED_CHANGE_ALTITUDE went out (autopilot clock), s."""
        self.altitude_commands_sent = 0
        self.altitude_commands_refused = 0
        self.trim_at_start_m_s = trim_at_start_m_s if name == "px4" else None
        self._restore_sent_s: float | None = None
        """When the last PARAM_SET of the start-up FW_AIRSPD_TRIM went out, s."""
        self.trim_restored = False
        """px4: PX4 echoed FW_AIRSPD_TRIM back at its start-up value."""

    @property
    def needs_restore(self) -> bool:
        """px4: FW_AIRSPD_TRIM was written and is not yet confirmed back at its start-up
        value."""
        return (
            self.trim_at_start_m_s is not None
            and self.speed_commands_sent > 0
            and not self.trim_restored
        )

    def restore_speed(self, encoder: mavlink.MAVLink, now_s: float) -> Message | None:
        """px4, when the node stops: PARAM_SET FW_AIRSPD_TRIM back to its start-up value,
        PX4_SPEED_PERIOD_S after the last write (autopilot clock ``now_s``) and again every
        period until PX4 echoes it (:meth:`on_param_value`); None when nothing needs setting
        back or the period has not passed. Any speed command still awaiting its echo is
        forgotten."""
        if not self.needs_restore or self.trim_at_start_m_s is None:
            return None
        self._speed_pending = None
        if now_s < self._next_px4_speed_s - 1e-9:
            return None  # the period between writes holds for this one too
        self._restore_sent_s = now_s
        self._next_px4_speed_s = now_s + PX4_SPEED_PERIOD_S
        return encoder.param_set_encode(
            self.target_system,
            mavlink.MAV_COMP_ID_AUTOPILOT1,
            PX4_SPEED_PARAM.encode("ascii"),
            self.trim_at_start_m_s,
            mavlink.MAV_PARAM_TYPE_REAL32,
        )

    def mode_changed(self) -> None:
        """The autopilot (re)entered the steering mode: its speed target was reset, and
        its GUIDED destination is where it was engaged (moved ahead at the next steer)."""
        self._speed_acked_m_s = None
        self._speed_pending = None
        self._next_reposition_s = None
        self._hold_altitude_msl_m = None
        self._altitude_acked = False
        self._altitude_sent_s = None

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
        out = [self._px4(encoder, decision, view)]
        speed = self._px4_speed(encoder, decision, now_s)
        if speed is not None:
            out.append(speed)
        return out

    def on_ack(self, ack: Message, now_s: float) -> None:
        """Read a COMMAND_ACK (GUIDED_CHANGE_SPEED's, GUIDED_CHANGE_ALTITUDE's and
        DO_REPOSITION's concern the profile)."""
        if ack.command == MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            if self.altitude_msl_m is None or self._altitude_sent_s is None:
                return
            if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                self._altitude_acked = True
            else:
                self.altitude_commands_refused += 1
                logger.warning(
                    "sysid %d: GUIDED_CHANGE_ALTITUDE %.1f m MSL refused (result %d); "
                    "sending again",
                    self.target_system,
                    self.altitude_msl_m,
                    ack.result,
                )
            return
        if ack.command == mavlink.MAV_CMD_DO_REPOSITION:
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                self.reposition_commands_refused += 1
                if self.reposition_commands_refused == 1:
                    logger.warning(
                        "sysid %d: DO_REPOSITION refused (result %d): if steering lapses the "
                        "aircraft flies back to where GUIDED was engaged",
                        self.target_system,
                        ack.result,
                    )
            return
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

    def on_param_value(self, message: Message, now_s: float) -> None:
        """Read a PARAM_VALUE: px4's echo of the FW_AIRSPD_TRIM it was sent."""
        if self.name != "px4" or message.param_id != PX4_SPEED_PARAM:
            return
        if self._restore_sent_s is not None and self.trim_at_start_m_s is not None:
            if not self.trim_restored and _same_speed(
                float(message.param_value), self.trim_at_start_m_s
            ):
                self.trim_restored = True
                logger.info(
                    "sysid %d: %s set back to %.2f m/s, its value when the node started",
                    self.target_system,
                    PX4_SPEED_PARAM,
                    self.trim_at_start_m_s,
                )
            return  # a late echo of a speed command: the restore is sent again
        if not self._speed_pending:
            return
        speed, _ = self._speed_pending
        self._speed_pending = None
        value = float(message.param_value)
        if _same_speed(value, speed):
            self._speed_acked_m_s = speed
        else:
            self.speed_commands_refused += 1
            logger.warning(
                "sysid %d: PX4 kept %s at %.2f m/s, not the %.2f m/s sent",
                self.target_system,
                PX4_SPEED_PARAM,
                value,
                speed,
            )

    def _px4_speed(
        self, encoder: mavlink.MAVLink, decision: Decision, now_s: float
    ) -> Message | None:
        """PARAM_SET FW_AIRSPD_TRIM when the speed command has moved (see the module doc)."""
        speed = self.clip_speed(decision.speed_m_s)
        pending = self._speed_pending
        if pending is not None and now_s - pending[1] > ACK_TIMEOUT_S:
            logger.warning(
                "sysid %d: no PARAM_VALUE for %s %.1f m/s; sending again",
                self.target_system,
                PX4_SPEED_PARAM,
                pending[0],
            )
            self._speed_pending = pending = None
        # A resend too waits for the period: the lost write may have landed.
        if pending is not None or now_s < self._next_px4_speed_s - 1e-9:
            return None
        if (
            self._speed_acked_m_s is not None
            and abs(speed - self._speed_acked_m_s) <= self.speed_threshold_m_s
        ):
            return None
        self._speed_pending = (speed, now_s)
        self._next_px4_speed_s = now_s + PX4_SPEED_PERIOD_S
        self.speed_commands_sent += 1
        return encoder.param_set_encode(
            self.target_system,
            mavlink.MAV_COMP_ID_AUTOPILOT1,
            PX4_SPEED_PARAM.encode("ascii"),
            speed,
            mavlink.MAV_PARAM_TYPE_REAL32,
        )

    def _ardupilot(
        self, encoder: mavlink.MAVLink, decision: Decision, view: VehicleView, now_s: float
    ) -> list[Message]:
        out: list[Message] = []
        speed = self.clip_speed(decision.speed_m_s)
        airspeed = view.airspeed_m_s if view.airspeed_m_s and view.airspeed_m_s > 1.0 else speed
        phi = clipped_bank_for_omega_rad(
            airspeed, decision.omega_enu_rad_s, self.limits.roll_limit_rad
        )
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
            logger.info(
                "sysid %d: no ACK for GUIDED_CHANGE_SPEED %.1f m/s; sending again",
                self.target_system,
                pending[0],
            )
            self._speed_pending = pending = None
        # A speed that has moved past the threshold from the one awaiting its ACK goes at
        # once: on a lossy link waiting for the ACK of a stale speed would hold the
        # aircraft at it for the whole ACK timeout.
        reference = self._speed_acked_m_s if pending is None else pending[0]
        if reference is None or abs(speed - reference) > self.speed_threshold_m_s:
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
        altitude = self._change_altitude(encoder, now_s)
        if altitude is not None:
            out.append(altitude)
        reposition = self._reposition(encoder, decision, now_s)
        if reposition is not None:
            out.append(reposition)
        return out

    def _change_altitude(self, encoder: mavlink.MAVLink, now_s: float) -> Message | None:
        """GUIDED_CHANGE_ALTITUDE to the layer: at the first steer after a mode change, then
        every ACK_TIMEOUT_S until ACCEPTED (refused or unanswered)."""
        if self.altitude_msl_m is None or self._altitude_acked:
            return None
        if self._altitude_sent_s is not None and now_s - self._altitude_sent_s <= ACK_TIMEOUT_S:
            return None
        self._altitude_sent_s = now_s
        self.altitude_commands_sent += 1
        return change_altitude_command(encoder, self.target_system, self.altitude_msl_m)

    def _reposition(
        self, encoder: mavlink.MAVLink, decision: Decision, now_s: float
    ) -> Message | None:
        settings = self.reposition
        own = decision.own
        if settings is None or own is None or decision.direction_enu is None:
            return None
        if self._next_reposition_s is not None and now_s < self._next_reposition_s - 1e-9:
            return None
        self._next_reposition_s = now_s + settings.period_s
        if self._hold_altitude_msl_m is None:
            # The layer, or else the altitude GUIDED was engaged at, which is ArduPlane's own
            # target then; resending the current altitude instead would let the target walk.
            self._hold_altitude_msl_m = (
                own.altitude_msl_m if self.altitude_msl_m is None else self.altitude_msl_m
            )
        east, north = decision.direction_enu
        ahead_m = settings.lead_s * math.hypot(own.velocity_north_m_s, own.velocity_east_m_s)
        lat, lon = ned_offset_to_geodetic_flat_rad(
            north * ahead_m, east * ahead_m, own.latitude_rad, own.longitude_rad
        )
        self.reposition_commands_sent += 1
        return reposition_command(
            encoder, self.target_system, lat, lon, self._hold_altitude_msl_m, settings.radius_m
        )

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
            float(enu_to_ned_turn_rate_rad_s(decision.omega_enu_rad_s)),
        )

    def _px4(self, encoder: mavlink.MAVLink, decision: Decision, view: VehicleView) -> Message:
        own = decision.own
        assert own is not None  # checked by steer()
        omega = decision.omega_enu_rad_s
        # PX4 reads only the direction and the curvature |a_n| / |v|^2 of this velocity;
        # at the ground speed, NPFG's curvature feed-forward V_g^2 kappa turns at omega.
        ground = math.hypot(own.velocity_north_m_s, own.velocity_east_m_s)
        moving = ground > MIN_GROUND_SPEED_M_S
        v = ground if moving else self.clip_speed(decision.speed_m_s)
        # NPFG steers the ground course onto the path's tangent, so the tangent is the
        # course: the yaw of an aircraft that sideslips 2 degrees (agent 1 of the real PX4
        # flight) made NPFG hold the course against a commanded turn of 0.03-0.05 rad/s.
        psi = (
            math.atan2(own.velocity_east_m_s, own.velocity_north_m_s) if moving else own.heading_rad
        )
        north_dir, east_dir = math.cos(psi), math.sin(psi)
        x, y, z = view.local_ned_m if view.local_ned_m is not None else (0.0, 0.0, 0.0)
        if self._altitude_ned_m is None:
            self._altitude_ned_m = z  # hold the altitude at which guidance took over
        right_ned = px4_right_of(north_dir, east_dir)
        # PX4: direction = -v x a, positive curvature = clockwise. A left (ENU positive)
        # turn is anticlockwise, so the normal acceleration points to the right.
        a_right = v * omega
        lookahead_s = 1.0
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
            a_right * right_ned[0],
            a_right * right_ned[1],
            0.0,
            0.0,
            0.0,
        )


def _same_speed(echoed_m_s: float, sent_m_s: float) -> bool:
    """Whether a PARAM_VALUE echo is the speed sent (a float32 round trip)."""
    return abs(echoed_m_s - sent_m_s) <= 1e-3 * max(1.0, abs(sent_m_s))


def px4_right_of(north: float, east: float) -> tuple[float, float]:
    """The NED horizontal unit vector 90 degrees clockwise of (north, east) (its right)."""
    return (-east, north)

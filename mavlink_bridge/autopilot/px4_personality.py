"""The SITL endpoint as PX4 fixed-wing (``formation sitl --autopilot px4``), sans-I/O.

What it does is read from PX4 main at 752ecd3d1b (the checkout the PX4 SITL runbook
builds; file and line references below are to it):

- HEARTBEAT autopilot MAV_AUTOPILOT_PX4, custom_mode packed as PX4 does (main mode in
  bits 16..23, sub mode in bits 24..31: OFFBOARD = 6 << 16 = 393216). It starts in
  POSCTL (straight on at its altitude, FW_AIRSPD_TRIM), as this fleet starts airborne.
- DO_SET_MODE (COMMAND_LONG) and SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, as
  Commander.cpp answers them: main mode 6 OFFBOARD is ACCEPTED while offboard setpoints
  stream (one within COM_OF_LOSS_T), else TEMPORARILY_REJECTED with a STATUSTEXT; 3
  POSCTL and 4 with sub mode 3 (AUTO.LOITER, a circle of NAV_LOITER_RAD round the point
  of entry) ACCEPTED; PX4's other modes are not modelled (TEMPORARILY_REJECTED); a main
  mode PX4 does not know (ArduPlane's GUIDED, 15) is ACCEPTED without a mode change.
- SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED), as mavlink_receiver.cpp and
  FixedWingModeManager.cpp take it: every valid one is an offboard signal (in any mode);
  in OFFBOARD it becomes the setpoint. With a velocity, the path is a line through the
  position along the velocity's direction, with the curvature
  :func:`px4_curvature_per_m` makes of the
  acceleration (positive clockwise, ``direction = -v x a``); NPFG's feed-forward turns
  at V_g x curvature and a course loop pulls onto the line. The velocity's magnitude and
  any speed are ignored (``cruising_speed = NAN; // ignored``): TECS flies
  FW_AIRSPD_TRIM, which PARAM_SET may change. z holds the altitude (home - z). Position
  only: fly towards the point. Invalid masks, FORCE and other frames are answered with
  PX4's STATUSTEXTs and dropped.
- DO_CHANGE_SPEED is ACCEPTED (navigator_main.cpp) but has no effect in OFFBOARD
  (FixedWingModeManager applies it in AUTO only, and every offboard setpoint resets the
  cruising speed); elsewhere it sets the airspeed.
- Offboard loss: in OFFBOARD, COM_OF_LOSS_T (1 s) without a setpoint is a failsafe to
  Position mode (COM_OBL_RC_ACT 0: HEARTBEAT POSCTL, straight on at its altitude and
  FW_AIRSPD_TRIM, "Failsafe activated"); when setpoints resume PX4 goes back to
  OFFBOARD by itself ("Onboard controller regained") after OFFBOARD_REGAIN_DELAY_S, as
  the real PX4 SITL did. A mode selected meanwhile ends that.

Not modelled: SET_ATTITUDE_TARGET (offboard attitude needs thrust and no TECS; ignored
and counted), MAV_FRAME_BODY_NED setpoints, missions, take-off and landing, the
ArduPilot-only commands (UNSUPPORTED, as PX4 answers them).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.frames import STANDARD_GRAVITY_M_S2, geodetic_to_ned_flat_m
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint, EndpointConfig, _Command
from mavlink_bridge.autopilot.loiter import LoiterTarget, loiter_bank_rad
from mavlink_bridge.autopilot.params import ParameterSpec, ParameterTable
from mavlink_bridge.autopilot.vehicle import AutopilotCommand, VehicleState
from mavlink_bridge.wire import units
from mavlink_bridge.wire.messages import FirmwareVersion, encode_flight_sw_version
from mavlink_bridge.wire.modes import Px4AutoSubMode, Px4MainMode, px4_custom_mode

PX4_VERSION = (1, 17, 0)
"""Reported in AUTOPILOT_VERSION (the runbook's main, after the v1.16 branch-off)."""
OFFBOARD_LOSS_TIMEOUT_S = 1.0
"""COM_OF_LOSS_T default, s."""
OFFBOARD_REGAIN_DELAY_S = 0.95
"""After the offboard-loss failsafe, how long setpoints stream before PX4 is back in
OFFBOARD, s: measured on the real PX4 SITL (docs/node.md, "Flown against real PX4"):
0.95 s after a restarted node's first setpoint, with no DO_SET_MODE sent."""
PATH_COURSE_GAIN_1_S = 0.5
"""Turn rate per radian of course error towards the setpoint's path, 1/s (NPFG stands-in)."""
PATH_TRACK_GAIN_RAD_PER_M = 0.01
"""Course offset per metre of cross-track error (capped at 45 degrees), rad/m."""
_IGNORE_POSITION = 0b111
_IGNORE_VELOCITY = 0b111 << 3
_IGNORE_ACCELERATION = 0b111 << 6
_FORCE_SET = 1 << 9


@dataclass(frozen=True)
class _Setpoint:
    """An offboard trajectory setpoint as FixedWingModeManager keeps it (local NED)."""

    position_ned_m: tuple[float, float, float] | None
    tangent_ned: tuple[float, float] | None
    """Unit direction of the velocity; None: a position-only setpoint."""
    curvature_per_m: float
    """Positive clockwise, 1/m."""


def px4_curvature_per_m(
    velocity_ned_m_s: tuple[float, float], acceleration_ned_m_s2: tuple[float, float]
) -> float:
    """The path curvature PX4 makes of an offboard velocity and acceleration, 1/m,
    positive clockwise seen from above, transcribed from FixedWingModeManager.cpp
    (752ecd3d1b, lines 2074-2082 and 1030-1034)::

        acceleration_normal = a - (a . v^) v^
        direction = -v^ x a_n^            (2-D cross product: x0 y1 - x1 y0)
        loiter_radius = direction |v|^2 / |a_n|
        curvature = 1 / loiter_radius     (0 when loiter_radius is not finite)

    and NPFG (navigateLoiter, lines 2621-2650) flies positive curvature clockwise.
    """
    vx, vy = velocity_ned_m_s
    speed = math.hypot(vx, vy)
    if speed <= 0.0:
        return 0.0
    tx, ty = vx / speed, vy / speed
    ax, ay = acceleration_ned_m_s2
    along = ax * tx + ay * ty
    nx, ny = ax - along * tx, ay - along * ty
    normal = math.hypot(nx, ny)
    if not normal > 0.0:
        return 0.0  # PX4: NaN radius, curvature 0
    direction = -(tx * (ny / normal) - ty * (nx / normal))
    return direction * normal / (speed * speed)


def px4_parameters(
    config: EndpointConfig, cruise_m_s: float, adsb_radius_m: float, adsb_rate_hz: float
) -> ParameterTable:
    """PX4's names for the limits the node reads, and the failsafe's; ADSB_* are the
    simulator's own (the ADS-B-in reports of the base endpoint)."""
    real = mavlink.MAV_PARAM_TYPE_REAL32
    int32 = mavlink.MAV_PARAM_TYPE_INT32
    v_lo, v_hi = float(math.ceil(config.v_min_m_s)), float(math.floor(config.v_max_m_s))
    roll_deg = round(math.degrees(config.bank_limit_rad), 3)
    return ParameterTable(
        [
            ParameterSpec("FW_AIRSPD_MIN", v_lo, v_lo, v_hi, real),
            ParameterSpec("FW_AIRSPD_TRIM", cruise_m_s, v_lo, v_hi, real),
            ParameterSpec("FW_AIRSPD_MAX", v_hi, v_lo, v_hi, real),
            ParameterSpec("FW_R_LIM", roll_deg, 1.0, roll_deg, real),
            ParameterSpec("COM_OF_LOSS_T", OFFBOARD_LOSS_TIMEOUT_S, 0.0, 60.0, real),
            ParameterSpec("COM_OBL_RC_ACT", 0, 0, 0, int32, False, True),
            ParameterSpec("NAV_LOITER_RAD", config.loiter_radius_m, 25.0, 1000.0, real),
            ParameterSpec("MAV_SYS_ID", config.system_id, 1, 255, int32, False, True),
            ParameterSpec("ADSB_LIST_RADIUS", adsb_radius_m, 0.0, 100_000.0, real),
            ParameterSpec("ADSB_LIST_MAX", 25, 1, 100, int32, True, True),
            ParameterSpec("ADSB_RATE_HZ", adsb_rate_hz, 0.1, 50.0, real),
        ]
    )


class Px4Endpoint(AutopilotEndpoint):
    """One simulated PX4 fixed-wing: the base endpoint's streams, parameters protocol and
    telemetry, with PX4's modes, offboard setpoints and offboard-loss failsafe."""

    ANNOUNCEMENT = "PX4 SITL endpoint sysid"

    def __init__(
        self,
        config: EndpointConfig,
        initial_state: VehicleState,
        now_s: float,
        rng: np.random.Generator | None = None,
    ) -> None:
        super().__init__(config, initial_state, now_s, rng)
        self.params = px4_parameters(
            config,
            self.params["AIRSPEED_CRUISE"],
            self.params["ADSB_LIST_RADIUS"],
            self.params["ADSB_RATE_HZ"],
        )
        self._px4_main = Px4MainMode.POSCTL
        self._px4_sub = 0
        self._offboard_signal_s = -math.inf
        self._setpoint: _Setpoint | None = None
        self._offboard_failsafe = False
        self._signal_resumed_s: float | None = None
        """During the failsafe: when the offboard signal came back, s."""
        self._manual_airspeed_m_s: float | None = None
        self._loiter_centre = (initial_state.latitude_rad, initial_state.longitude_rad)

    # ---- public

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode as PX4 packs it."""
        return px4_custom_mode(self._px4_main, self._px4_sub)

    @property
    def offboard_failsafe(self) -> bool:
        """True while OFFBOARD was lost to the Position-mode failsafe."""
        return self._offboard_failsafe

    def command(self, now_s: float) -> AutopilotCommand:
        """What the aircraft holds: the offboard path, POSCTL's straight line, a loiter."""
        airspeed = self._airspeed_setpoint()
        altitude = self._altitude_target_m
        if self._px4_main == Px4MainMode.OFFBOARD and self._setpoint is not None:
            return AutopilotCommand(airspeed, altitude, turn_rate_ned_rad_s=self._path_rate())
        if self._px4_main == Px4MainMode.AUTO:
            centre = LoiterTarget(
                *self._loiter_centre, altitude, self.params["NAV_LOITER_RAD"], True
            )
            limit = math.radians(self.params["FW_R_LIM"])
            return AutopilotCommand(
                airspeed, altitude, bank_rad=loiter_bank_rad(centre, self._state, limit)
            )
        return AutopilotCommand(airspeed, altitude, turn_rate_ned_rad_s=self._cruise_rate())

    # ---- modes

    def _airspeed_setpoint(self) -> float:
        if self._px4_main == Px4MainMode.OFFBOARD:
            return self.params["FW_AIRSPD_TRIM"]  # offboard speed is ignored
        if self._manual_airspeed_m_s is not None:
            return self._manual_airspeed_m_s
        return self.params["FW_AIRSPD_TRIM"]

    def _offboard_available(self, now_s: float) -> bool:
        return now_s - self._offboard_signal_s <= self.params["COM_OF_LOSS_T"]

    def _enter(self, main: Px4MainMode, sub: int, now_s: float, text: str | None) -> None:
        self._px4_main, self._px4_sub = main, sub
        self._altitude_target_m = self._state.altitude_msl_m
        self._cruise_course_rad = self._state.course_rad
        if main == Px4MainMode.AUTO:
            self._loiter_centre = (self._state.latitude_rad, self._state.longitude_rad)
        if main != Px4MainMode.OFFBOARD:
            self._setpoint = None
        if text is not None:
            self._text(text, mavlink.MAV_SEVERITY_INFO)

    def _px4_set_mode(self, base_mode: float, main: float, sub: float, now_s: float) -> int:
        if not self._finite(base_mode, main, sub):
            return mavlink.MAV_RESULT_DENIED
        if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_DENIED  # base-mode-only changes: not modelled
        try:
            wanted = Px4MainMode(int(main))
        except ValueError:
            return mavlink.MAV_RESULT_ACCEPTED  # Commander: TRANSITION_NOT_CHANGED
        self._offboard_failsafe = False  # a mode selected ends the failsafe's hold
        self._signal_resumed_s = None
        if wanted == Px4MainMode.OFFBOARD:
            if not self._offboard_available(now_s):
                self._text(
                    "Switching to Offboard is currently not available",
                    mavlink.MAV_SEVERITY_WARNING,
                )
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            if self._px4_main != Px4MainMode.OFFBOARD:
                self._enter(Px4MainMode.OFFBOARD, 0, now_s, None)
            return mavlink.MAV_RESULT_ACCEPTED
        if wanted == Px4MainMode.POSCTL:
            self._enter(Px4MainMode.POSCTL, 0, now_s, None)
            return mavlink.MAV_RESULT_ACCEPTED
        if wanted == Px4MainMode.AUTO and int(sub) == Px4AutoSubMode.LOITER:
            self._enter(Px4MainMode.AUTO, int(Px4AutoSubMode.LOITER), now_s, None)
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # PX4's other modes: not modelled

    def _cmd_do_set_mode(self, cmd: _Command, now_s: float) -> int:
        return self._px4_set_mode(cmd.params[0], cmd.params[1], cmd.params[2], now_s)

    def _on_set_mode(self, message: Message, now_s: float) -> None:
        custom = int(message.custom_mode)
        result = self._px4_set_mode(
            float(message.base_mode), float((custom >> 16) & 0xFF), float(custom >> 24), now_s
        )
        self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, message)

    def _update_failsafe(self, now_s: float) -> None:
        if self._px4_main == Px4MainMode.OFFBOARD and not self._offboard_available(now_s):
            self._enter(Px4MainMode.POSCTL, 0, now_s, None)
            self._offboard_failsafe = True
            self._text(
                "Failsafe activated: no offboard, Position mode", mavlink.MAV_SEVERITY_WARNING
            )
        elif self._offboard_failsafe and self._offboard_available(now_s):
            if self._signal_resumed_s is None:
                self._signal_resumed_s = now_s
            if now_s - self._signal_resumed_s >= OFFBOARD_REGAIN_DELAY_S - 1e-9:
                self._offboard_failsafe = False
                self._signal_resumed_s = None
                self._enter(Px4MainMode.OFFBOARD, 0, now_s, "Onboard controller regained")
        elif self._offboard_failsafe:
            self._signal_resumed_s = None

    def _command_table(self) -> dict[int, Callable[[_Command, float], int]]:
        table = dict(super()._command_table())
        for ardupilot_only in (43000, 43001, 43002, mavlink.MAV_CMD_DO_REPOSITION):
            table.pop(ardupilot_only, None)  # UNSUPPORTED, as PX4 answers them
        return table

    def _cmd_do_change_speed(self, cmd: _Command, now_s: float) -> int:
        speed_type, speed_m_s = cmd.params[0], cmd.params[1]
        if self._finite(speed_type, speed_m_s) and speed_type == 0.0 and speed_m_s > 0:
            if self._px4_main != Px4MainMode.OFFBOARD:
                lo, hi = self.params["FW_AIRSPD_MIN"], self.params["FW_AIRSPD_MAX"]
                self._manual_airspeed_m_s = min(hi, max(lo, speed_m_s))
        return mavlink.MAV_RESULT_ACCEPTED  # navigator ACKs it whatever happens

    # ---- setpoints

    def _on_set_attitude_target(self, message: Message, now_s: float) -> None:
        self._counts.steering_ignored += 1

    def _on_set_position_target(self, message: Message, now_s: float) -> None:
        if message.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self._counts.steering_ignored += 1
            self._text(
                f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {message.coordinate_frame} "
                "unsupported",
                mavlink.MAV_SEVERITY_CRITICAL,
            )
            return
        mask = int(message.type_mask)

        def vector(bits: int, values: tuple[float, float, float]) -> tuple[float, ...] | None:
            return None if mask & bits == bits else values

        position = vector(_IGNORE_POSITION, (message.x, message.y, message.z))
        velocity = vector(_IGNORE_VELOCITY, (message.vx, message.vy, message.vz))
        acceleration = vector(_IGNORE_ACCELERATION, (message.afx, message.afy, message.afz))
        if acceleration is not None and mask & _FORCE_SET:
            self._counts.steering_rejected += 1
            self._text(
                "SET_POSITION_TARGET_LOCAL_NED force not supported", mavlink.MAV_SEVERITY_CRITICAL
            )
            return
        if position is None and velocity is None and acceleration is None:
            self._counts.steering_rejected += 1
            self._text("SET_POSITION_TARGET_LOCAL_NED invalid", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if not all(self._finite(*v) for v in (position, velocity, acceleration) if v):
            self._counts.steering_rejected += 1
            return
        self._offboard_signal_s = now_s
        self._update_failsafe(now_s)
        if self._px4_main != Px4MainMode.OFFBOARD:
            return  # PX4 publishes the setpoint only in OFFBOARD
        tangent = None
        curvature = 0.0
        if velocity is not None:
            speed = math.hypot(velocity[0], velocity[1])
            if speed > 0:
                tangent = (velocity[0] / speed, velocity[1] / speed)
            if acceleration is not None:
                curvature = px4_curvature_per_m(
                    (velocity[0], velocity[1]), (acceleration[0], acceleration[1])
                )
        if position is None and tangent is None:
            return  # nothing a fixed-wing path can be made of: the last setpoint holds
        self._setpoint = _Setpoint(
            None if position is None else (position[0], position[1], position[2]),
            tangent,
            curvature,
        )
        if position is not None:
            self._altitude_target_m = self._home[2] - position[2]
        self._last_steering_s = now_s

    def _local_ne(self) -> tuple[float, float]:
        s = self._state
        north, east, _ = geodetic_to_ned_flat_m(
            s.latitude_rad, s.longitude_rad, s.altitude_msl_m, *self._home
        )
        return north, east

    def _path_rate(self) -> float:
        setpoint = self._setpoint
        assert setpoint is not None  # checked by command()
        s = self._state
        north, east = self._local_ne()
        vn, ve, _ = s.velocity_ned_m_s
        ground = math.hypot(vn, ve)
        if setpoint.tangent_ned is None:
            assert setpoint.position_ned_m is not None
            dn, de = setpoint.position_ned_m[0] - north, setpoint.position_ned_m[1] - east
            desired = math.atan2(de, dn)
            feed_forward = 0.0
        else:
            tn, te = setpoint.tangent_ned
            desired = math.atan2(te, tn)
            if setpoint.position_ned_m is not None:
                # Signed distance to the right of the path line; steer back onto it.
                dn = north - setpoint.position_ned_m[0]
                de = east - setpoint.position_ned_m[1]
                right_m = -te * dn + tn * de
                offset = max(-math.pi / 4, min(math.pi / 4, PATH_TRACK_GAIN_RAD_PER_M * right_m))
                desired -= offset
            feed_forward = ground * setpoint.curvature_per_m  # positive clockwise = right
        error = units.wrap_pi(desired - s.course_rad)
        rate = feed_forward + PATH_COURSE_GAIN_1_S * error
        limit = min(
            self.config.omega_max_rad_s,
            STANDARD_GRAVITY_M_S2
            * math.tan(math.radians(self.params["FW_R_LIM"]))
            / max(s.airspeed_m_s, 1.0),
        )
        return max(-limit, min(limit, rate))

    # ---- telemetry

    def _heartbeat(self, now_s: float) -> Message:
        base_mode = (
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
        if self._px4_main in (Px4MainMode.AUTO, Px4MainMode.OFFBOARD):
            base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        else:
            base_mode |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self._armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self._armed else mavlink.MAV_STATE_STANDBY
        if self._offboard_failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        return self._encoder.heartbeat_encode(
            mavlink.MAV_TYPE_FIXED_WING,
            mavlink.MAV_AUTOPILOT_PX4,
            base_mode,
            self.custom_mode,
            status,
            3,
        )

    def _autopilot_version(self) -> Message:
        major, minor, patch = PX4_VERSION
        version = encode_flight_sw_version(
            FirmwareVersion(major, minor, patch, mavlink.FIRMWARE_VERSION_TYPE_DEV)
        )
        base = super()._autopilot_version()
        base.flight_sw_version = version
        return base

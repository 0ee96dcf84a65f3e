"""Profile message content: ardupilot roll and speed, velocity, px4 (content only)."""

from __future__ import annotations

import itertools
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.frames import STANDARD_GRAVITY_M_S2, geodetic_to_ned_flat_m
from guidance.node import Decision, OwnState, SteeringMode
from mavlink_bridge.companion.profiles import (
    MAV_CMD_GUIDED_CHANGE_SPEED,
    POSITION_VELOCITY_ACCEL_TYPE_MASK,
    PX4_MAIN_MODE_OFFBOARD,
    ROLL_ONLY_TYPE_MASK,
    VELOCITY_YAW_RATE_TYPE_MASK,
    ProfileError,
    RepositionSettings,
    SteeringProfile,
    VehicleLimits,
    VehicleView,
    clipped_bank_for_omega_rad,
    mode_engaged,
    set_mode_command,
)
from mavlink_bridge.wire import units
from mavlink_bridge.wire.modes import PlaneMode

LIMITS = VehicleLimits(math.radians(35.0), 24.0, 38.0)
NO_VIEW = VehicleView(None, None)


def _encoder() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, 1, 191)


def _decision(v: float, omega: float, heading_rad: float = 0.3, time_s: float = 5.0) -> Decision:
    own = OwnState(time_s, -0.6, 2.6, 400.0, 25.0, 8.0, heading_rad)
    return Decision(time_s, SteeringMode.FORMATION, v, omega, own)


def _roundtrip(message: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """Pack and decode, so the test sees what goes on the wire (float32, scaled ints)."""
    encoder = _encoder()
    return mavlink.MAVLink(None, 255, 0).decode(bytearray(message.pack(encoder)))


@pytest.mark.parametrize(
    ("v", "omega", "expected_deg"),
    [
        (30.0, 0.1, -math.degrees(math.atan(3.0 / STANDARD_GRAVITY_M_S2))),  # left: roll left
        (30.0, -0.1, math.degrees(math.atan(3.0 / STANDARD_GRAVITY_M_S2))),
        (30.0, 0.0, 0.0),
        (38.0, -0.5, 35.0),  # atan(19 / g) = 62.7 deg: clipped to the roll limit
        (38.0, 0.5, -35.0),
    ],
)
def test_ardupilot_roll_only_attitude_target(v: float, omega: float, expected_deg: float) -> None:
    profile = SteeringProfile("ardupilot", 1, LIMITS)
    messages = profile.steer(_encoder(), _decision(v, omega), NO_VIEW, 5.0)
    attitude = _roundtrip(messages[0])
    assert attitude.get_type() == "SET_ATTITUDE_TARGET"
    assert attitude.type_mask == ROLL_ONLY_TYPE_MASK == 198
    assert (attitude.target_system, attitude.target_component) == (1, 1)
    roll, pitch, yaw = units.quaternion_to_euler_rad(tuple(attitude.q))
    assert math.degrees(roll) == pytest.approx(expected_deg, abs=1e-4)
    assert pitch == pytest.approx(0.0, abs=1e-6) and yaw == pytest.approx(0.0, abs=1e-6)


def test_ardupilot_bank_uses_the_measured_airspeed() -> None:
    """A coordinated turn rate is g tan(phi) / V_air: the bank follows the actual speed."""
    profile = SteeringProfile("ardupilot", 1, LIMITS)
    view = VehicleView(airspeed_m_s=25.0, local_ned_m=None)
    attitude = _roundtrip(profile.steer(_encoder(), _decision(30.0, -0.1), view, 5.0)[0])
    roll, _, _ = units.quaternion_to_euler_rad(tuple(attitude.q))
    assert roll == pytest.approx(math.atan(2.5 / STANDARD_GRAVITY_M_S2), abs=1e-5)
    assert clipped_bank_for_omega_rad(30.0, -0.1, 1.0) == pytest.approx(math.atan(3.0 / 9.80665))


def _speed_commands(messages: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
    return [
        m
        for m in messages
        if m.get_type() == "COMMAND_LONG" and m.command == MAV_CMD_GUIDED_CHANGE_SPEED
    ]


def _ack(result: int) -> mavlink.MAVLink_message:
    return _encoder().command_ack_encode(MAV_CMD_GUIDED_CHANGE_SPEED, result)


def test_speed_change_only_beyond_the_threshold_and_acked() -> None:
    profile = SteeringProfile("ardupilot", 1, LIMITS, speed_threshold_m_s=0.5)
    enc = _encoder()
    first = _speed_commands(profile.steer(enc, _decision(30.0, 0.0), NO_VIEW, 0.0))
    assert len(first) == 1
    assert (first[0].param1, first[0].param2, first[0].param3) == (0, 30.0, 0)
    # Awaiting the ACK: nothing within the threshold of the speed in flight, but a large
    # change goes at once (issue 15: on a lossy link it waited for the whole ACK timeout).
    assert not _speed_commands(profile.steer(enc, _decision(30.4, 0.0), NO_VIEW, 0.05))
    changed = _speed_commands(profile.steer(enc, _decision(33.0, 0.0), NO_VIEW, 0.1))
    assert len(changed) == 1 and changed[0].param2 == pytest.approx(33.0)
    profile.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED), 0.15)
    # Within the threshold of the acknowledged 33 m/s: nothing.
    assert not _speed_commands(profile.steer(enc, _decision(33.4, 0.0), NO_VIEW, 0.2))
    moved = _speed_commands(profile.steer(enc, _decision(33.6, 0.0), NO_VIEW, 0.3))
    assert len(moved) == 1 and moved[0].param2 == pytest.approx(33.6)
    # Refused: counted, and sent again on the next decision.
    profile.on_ack(_ack(mavlink.MAV_RESULT_FAILED), 0.35)
    assert profile.speed_commands_refused == 1
    assert len(_speed_commands(profile.steer(enc, _decision(33.6, 0.0), NO_VIEW, 0.4))) == 1


def test_speed_change_resent_when_no_ack_comes() -> None:
    profile = SteeringProfile("ardupilot", 1, LIMITS)
    enc = _encoder()
    assert _speed_commands(profile.steer(enc, _decision(30.0, 0.0), NO_VIEW, 0.0))
    assert not _speed_commands(profile.steer(enc, _decision(30.0, 0.0), NO_VIEW, 0.9))
    assert _speed_commands(profile.steer(enc, _decision(30.0, 0.0), NO_VIEW, 1.1))


def test_speed_clipped_to_the_airspeed_parameters() -> None:
    profile = SteeringProfile("ardupilot", 1, VehicleLimits(0.6, 25.0, 30.0))
    sent = _speed_commands(profile.steer(_encoder(), _decision(37.0, 0.0), NO_VIEW, 0.0))
    assert sent[0].param2 == 30.0


def test_mode_change_resets_the_speed_target() -> None:
    profile = SteeringProfile("ardupilot", 1, LIMITS)
    enc = _encoder()
    profile.steer(enc, _decision(30.0, 0.0), NO_VIEW, 0.0)
    profile.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED), 0.1)
    assert not _speed_commands(profile.steer(enc, _decision(30.0, 0.0), NO_VIEW, 0.2))
    profile.mode_changed()
    assert _speed_commands(profile.steer(enc, _decision(30.0, 0.0), NO_VIEW, 0.3))


def test_velocity_profile_velocity_and_yaw_rate() -> None:
    profile = SteeringProfile("velocity", 3, LIMITS)
    heading = math.radians(60.0)
    message = _roundtrip(profile.steer(_encoder(), _decision(30.0, 0.1, heading), NO_VIEW, 5.0)[0])
    assert message.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert message.type_mask == VELOCITY_YAW_RATE_TYPE_MASK == 1479
    assert message.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert message.target_system == 3
    assert message.vx == pytest.approx(30.0 * math.cos(heading), rel=1e-6)
    assert message.vy == pytest.approx(30.0 * math.sin(heading), rel=1e-6)
    assert message.vz == 0.0
    # ENU omega > 0 turns left; NED yaw rate > 0 turns right.
    assert message.yaw_rate == pytest.approx(-0.1, rel=1e-6)
    assert message.time_boot_ms == 5000


@pytest.mark.parametrize("speed_m_s", [24.0, 38.0, 10.0, 50.0])
def test_velocity_setpoint_stays_inside_the_airspeed_limits_on_the_wire(speed_m_s: float) -> None:
    """At v_min or v_max, the float32 components must not put |v| outside the limits (the
    endpoint, like an autopilot, drops such a setpoint: measured as a 3 s failsafe)."""
    profile = SteeringProfile("velocity", 1, LIMITS)
    for heading_deg in range(0, 360, 7):
        decision = _decision(speed_m_s, 0.0, math.radians(heading_deg))
        message = _roundtrip(profile.steer(_encoder(), decision, NO_VIEW, 5.0)[0])
        magnitude = math.sqrt(message.vx**2 + message.vy**2 + message.vz**2)
        assert LIMITS.airspeed_min_m_s <= magnitude <= LIMITS.airspeed_max_m_s


def _px4_direction(message: mavlink.MAVLink_message) -> float:
    """PX4's ``direction = -v^ x a_n^`` (FixedWingModeManager.cpp, 752ecd3d1b): +1 is a
    clockwise path (NPFG's loiter_direction_multiplier), -1 anticlockwise."""
    speed = math.hypot(message.vx, message.vy)
    tx, ty = message.vx / speed, message.vy / speed
    along = message.afx * tx + message.afy * ty
    nx, ny = message.afx - along * tx, message.afy - along * ty
    norm = math.hypot(nx, ny)
    return -(tx * ny / norm - ty * nx / norm)


@pytest.mark.parametrize(
    ("omega", "heading_rad", "expected_direction"),
    [
        (0.1, math.pi / 2, -1.0),  # left (ENU positive) = anticlockwise for PX4
        (-0.1, math.pi / 2, 1.0),  # right = clockwise
        (0.05, 0.0, -1.0),
        (0.05, -2.5, -1.0),
    ],
)
def test_px4_turn_direction_is_pxs_curvature_convention(
    omega: float, heading_rad: float, expected_direction: float
) -> None:
    """Issue 14: the acceleration to the left of v was flown as a right turn."""
    profile = SteeringProfile("px4", 2, LIMITS)
    view = VehicleView(None, (100.0, -50.0, -400.0))
    message = _roundtrip(
        profile.steer(_encoder(), _decision(30.0, omega, heading_rad), view, 5.0)[0]
    )
    assert _px4_direction(message) == pytest.approx(expected_direction)


def test_px4_position_velocity_and_normal_acceleration() -> None:
    """Heading east, ground speed hypot(25, 8), turning left at 0.1 rad/s: the acceleration
    V_g omega points south (the right of east), and PX4's radius |v|^2 / |a_n| is V_g / omega,
    so NPFG's feed-forward turn rate V_g / radius is omega."""
    profile = SteeringProfile("px4", 2, LIMITS)
    view = VehicleView(None, (100.0, -50.0, -400.0))
    ground = math.hypot(25.0, 8.0)
    own = OwnState(5.0, -0.6, 2.6, 400.0, 0.0, ground, math.pi / 2)  # moving east
    decision = Decision(5.0, SteeringMode.FORMATION, 30.0, 0.1, own)
    messages = profile.steer(_encoder(), decision, view, 5.0)
    message = _roundtrip(messages[0])
    assert message.type_mask == POSITION_VELOCITY_ACCEL_TYPE_MASK == 3072
    assert (message.x, message.y, message.z) == pytest.approx(
        (100.0, -50.0 + ground, -400.0), abs=1e-3
    )
    assert (message.vx, message.vy, message.vz) == pytest.approx((0.0, ground, 0.0), abs=1e-4)
    assert (message.afx, message.afy, message.afz) == pytest.approx(
        (-0.1 * ground, 0.0, 0.0), abs=1e-4
    )
    radius = (message.vx**2 + message.vy**2) / math.hypot(message.afx, message.afy)
    assert ground / radius == pytest.approx(0.1, rel=1e-5)
    # The altitude of the first setpoint is held even when the aircraft moves.
    later = profile.steer(_encoder(), decision, VehicleView(None, (0.0, 0.0, -380.0)), 5.1)
    assert _roundtrip(later[0]).z == pytest.approx(-400.0)


def test_px4_path_tangent_is_the_ground_course_not_the_yaw() -> None:
    """NPFG steers the ground course onto the setpoint's tangent. On the real PX4 SITL one
    SIH airplane flew with its yaw 2 degrees right of its course; a tangent along the yaw
    made NPFG hold that course against the law's left turn of 0.03-0.05 rad/s for minutes."""
    profile = SteeringProfile("px4", 2, LIMITS)
    view = VehicleView(None, (0.0, 0.0, -100.0))
    course = math.radians(92.0)
    own = OwnState(
        5.0, -0.6, 2.6, 400.0, 12.5 * math.cos(course), 12.5 * math.sin(course), math.radians(94.0)
    )
    message = _roundtrip(
        profile.steer(
            _encoder(), Decision(5.0, SteeringMode.FORMATION, 12.5, 0.04, own), view, 5.0
        )[0]
    )
    assert math.atan2(message.vy, message.vx) == pytest.approx(course, abs=1e-5)
    assert math.atan2(message.y, message.x) == pytest.approx(course, abs=1e-5)
    # The acceleration stays normal to the velocity, to its right for a left omega.
    assert message.vx * message.afx + message.vy * message.afy == pytest.approx(0.0, abs=1e-4)
    assert _px4_direction(message) == pytest.approx(-1.0)


def _param_value(name: str, value: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_param_value_message(
        name.encode("ascii"), value, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0
    )


def test_px4_speed_is_fw_airspd_trim_with_threshold_period_and_echo() -> None:
    """PX4 ignores offboard speeds (cruising_speed = NAN) and DO_CHANGE_SPEED in OFFBOARD;
    TECS flies FW_AIRSPD_TRIM, so the command is written there."""
    profile = SteeringProfile("px4", 2, LIMITS, speed_threshold_m_s=0.5)
    first = profile.steer(_encoder(), _decision(40.0, 0.0), NO_VIEW, 5.0)
    assert len(first) == 2
    param = _roundtrip(first[1])
    assert param.get_type() == "PARAM_SET" and param.param_id == "FW_AIRSPD_TRIM"
    assert param.param_value == pytest.approx(38.0)  # clipped to FW_AIRSPD_MAX
    assert param.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    # Nothing while the echo is awaited; the echo acknowledges it.
    assert len(profile.steer(_encoder(), _decision(30.0, 0.0), NO_VIEW, 5.1)) == 1
    profile.on_param_value(_param_value("FW_AIRSPD_TRIM", 38.0), 5.2)
    # Within the threshold: nothing; beyond it, but within 2.5 s of the last: nothing.
    assert len(profile.steer(_encoder(), _decision(37.7, 0.0), NO_VIEW, 5.3)) == 1
    assert len(profile.steer(_encoder(), _decision(30.0, 0.0), NO_VIEW, 5.5)) == 1
    assert len(profile.steer(_encoder(), _decision(30.0, 0.0), NO_VIEW, 7.4)) == 1
    again = profile.steer(_encoder(), _decision(30.0, 0.0), NO_VIEW, 7.5)
    assert len(again) == 2 and _roundtrip(again[1]).param_value == pytest.approx(30.0)
    # PX4 kept another value: counted as refused.
    profile.on_param_value(_param_value("FW_AIRSPD_TRIM", 38.0), 7.6)
    assert profile.speed_commands_refused == 1


# PX4 saves its parameters 300 ms after a write, or 2 s after the previous save if that is
# later (autosave.cpp 55-70), and a write during a save fails its verification
# (parameters.cpp 812-835), whose retry hung a real PX4 SITL (issue 14's flight). Writes
# at least 2.3 s apart never meet a save their predecessor caused.
PX4_SAVE_DELAY_S = 0.3
PX4_SAVE_RATE_LIMIT_S = 2.0


def _param_sets(messages: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
    return [m for m in map(_roundtrip, messages) if m.get_type() == "PARAM_SET"]


def test_px4_speed_writes_stay_clear_of_pxs_parameter_saves_even_when_resent() -> None:
    profile = SteeringProfile("px4", 2, LIMITS, speed_threshold_m_s=0.1)
    times = []
    for k in range(200):  # 20 s of decisions at 10 Hz, a new speed each time, no echo
        t = 5.0 + 0.1 * k
        if _param_sets(profile.steer(_encoder(), _decision(25.0 + k % 7, 0.0), NO_VIEW, t)):
            times.append(t)
    assert len(times) >= 5
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert min(gaps) > PX4_SAVE_DELAY_S + PX4_SAVE_RATE_LIMIT_S


def test_px4_restore_at_exit_writes_the_start_up_trim_a_period_after_the_last_write() -> None:
    profile = SteeringProfile("px4", 2, LIMITS, trim_at_start_m_s=30.0)
    assert profile.restore_speed(_encoder(), 4.0) is None  # nothing written yet
    assert not profile.needs_restore
    assert _param_sets(profile.steer(_encoder(), _decision(25.0, 0.0), NO_VIEW, 5.0))
    assert profile.needs_restore
    assert profile.restore_speed(_encoder(), 6.0) is None  # too soon after the write
    message = profile.restore_speed(_encoder(), 7.5)
    assert message is not None
    restore = _roundtrip(message)
    assert restore.param_id == "FW_AIRSPD_TRIM" and restore.param_value == pytest.approx(30.0)
    # A late echo of the speed command is not the restore's; the start-up value is.
    profile.on_param_value(_param_value("FW_AIRSPD_TRIM", 25.0), 7.6)
    assert profile.needs_restore
    profile.on_param_value(_param_value("FW_AIRSPD_TRIM", 30.0), 7.7)
    assert not profile.needs_restore and profile.trim_restored
    assert profile.restore_speed(_encoder(), 20.0) is None  # done: nothing more is sent


def test_mode_commands_and_engaged_modes() -> None:
    enc = _encoder()
    guided = set_mode_command(enc, 4, "ardupilot")
    assert guided.command == mavlink.MAV_CMD_DO_SET_MODE
    assert (guided.param1, guided.param2) == (1, int(PlaneMode.GUIDED))
    offboard = set_mode_command(enc, 4, "px4")
    assert (offboard.param1, offboard.param2, offboard.param3) == (1, PX4_MAIN_MODE_OFFBOARD, 0)
    assert mode_engaged(15, "ardupilot") and not mode_engaged(12, "ardupilot")
    assert mode_engaged(PX4_MAIN_MODE_OFFBOARD << 16, "px4")
    assert not mode_engaged(4 << 16 | 4 << 24, "px4")  # AUTO.LOITER


def test_stop_decision_sends_nothing_and_unknown_profile_fails() -> None:
    profile = SteeringProfile("ardupilot", 1, LIMITS)
    stop = Decision(1.0, SteeringMode.STOP, math.nan, math.nan, None)
    assert profile.steer(_encoder(), stop, NO_VIEW, 1.0) == []
    with pytest.raises(ProfileError, match="unknown profile"):
        SteeringProfile("inav", 1, LIMITS)  # type: ignore[arg-type]


def _reposition_profile(period_s: float = 2.0, lead_s: float = 5.0) -> SteeringProfile:
    return SteeringProfile(
        "ardupilot", 1, LIMITS, reposition=RepositionSettings(period_s, lead_s, 300.0)
    )


def _along_p(time_s: float, altitude_msl_m: float = 400.0) -> Decision:
    """Flying east at 20 m/s with p = east (ENU (1, 0))."""
    own = OwnState(time_s, math.radians(-35.0), math.radians(149.0), altitude_msl_m, 0.0, 20.0, 1.5)
    return Decision(time_s, SteeringMode.FORMATION, 30.0, 0.0, own, direction_enu=(1.0, 0.0))


def _repositions(messages: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
    wire = [_roundtrip(m) for m in messages]
    assert not [m for m in wire if m.get_type() == "COMMAND_LONG" and m.command == 192]
    return [m for m in wire if m.get_type() == "COMMAND_INT" and m.command == 192]


def test_ardupilot_do_reposition_is_a_command_int_ahead_along_p_at_the_held_altitude() -> None:
    profile = _reposition_profile()
    (cmd,) = _repositions(profile.steer(_encoder(), _along_p(10.0), NO_VIEW, 10.0))
    assert cmd.frame == mavlink.MAV_FRAME_GLOBAL  # z is MSL, as GLOBAL_POSITION_INT.alt
    assert cmd.param1 == -1.0  # default speed
    assert not int(cmd.param2) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    assert cmd.param3 == 300.0 and cmd.param4 == 0.0  # radius, clockwise
    assert cmd.z == pytest.approx(400.0)
    north_m, east_m, _ = geodetic_to_ned_flat_m(
        units.degE7_to_rad(cmd.x),
        units.degE7_to_rad(cmd.y),
        0.0,
        math.radians(-35.0),
        math.radians(149.0),
        0.0,
    )
    assert east_m == pytest.approx(5.0 * 20.0, abs=0.05)  # lead 5 s at 20 m/s ground speed
    assert north_m == pytest.approx(0.0, abs=0.05)
    assert profile.reposition_commands_sent == 1


def test_ardupilot_do_reposition_every_period_of_the_autopilot_clock() -> None:
    profile = _reposition_profile(period_s=2.0)
    sent_at = []
    for k in range(101):  # 10 s of decisions at 10 Hz
        t = 10.0 + 0.1 * k
        if _repositions(profile.steer(_encoder(), _along_p(t, 400.0 + k), NO_VIEW, t)):
            sent_at.append(round(t, 6))
    assert sent_at == [10.0, 12.0, 14.0, 16.0, 18.0, 20.0]
    # The altitude stays the one steering started at: the target does not walk with errors.
    (cmd,) = _repositions(profile.steer(_encoder(), _along_p(22.0, 480.0), NO_VIEW, 22.0))
    assert cmd.z == pytest.approx(400.0)
    # Re-entering GUIDED resets the destination there: moved ahead at once, new altitude.
    profile.mode_changed()
    (cmd,) = _repositions(profile.steer(_encoder(), _along_p(22.5, 450.0), NO_VIEW, 22.5))
    assert cmd.z == pytest.approx(450.0)


def test_do_reposition_only_for_ardupilot_and_refusals_are_counted() -> None:
    velocity = SteeringProfile("velocity", 1, LIMITS, reposition=RepositionSettings())
    assert not _repositions(velocity.steer(_encoder(), _along_p(1.0), NO_VIEW, 1.0))
    off = SteeringProfile("ardupilot", 1, LIMITS)
    assert not _repositions(off.steer(_encoder(), _along_p(1.0), NO_VIEW, 1.0))
    profile = _reposition_profile()
    profile.steer(_encoder(), _along_p(1.0), NO_VIEW, 1.0)
    ack = mavlink.MAVLink_command_ack_message(192, mavlink.MAV_RESULT_UNSUPPORTED, 0, 0, 1, 191)
    profile.on_ack(ack, 1.1)
    assert profile.reposition_commands_refused == 1

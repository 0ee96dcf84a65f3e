"""The sans-I/O endpoint against a fake ground station, on the simulated clock.

The aircraft is the kinematic stand-in fleet, not JSBSim.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from bridge_harness import make_harness
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.modes import PlaneMode

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
FAILED = mavlink.MAV_RESULT_FAILED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
GUIDED_CHANGE_SPEED = 43000
GUIDED_CHANGE_ALTITUDE = 43001


def test_heartbeat_identifies_an_armed_arduplane_in_cruise() -> None:
    h = make_harness()
    h.run_for(3.0)
    beats = h.messages("HEARTBEAT")
    assert 3 <= len(beats) <= 4  # 1 Hz, the first at start
    hb = beats[-1]
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == PlaneMode.CRUISE == 7
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    # nothing else streams until asked, like ArduPlane SITL
    assert not h.messages("ATTITUDE")


@pytest.mark.parametrize(
    ("message_id", "type_name", "rate_hz"),
    [
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE", 10.0),
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "GLOBAL_POSITION_INT", 25.0),
        (mavlink.MAVLINK_MSG_ID_SYS_STATUS, "SYS_STATUS", 2.0),
        (mavlink.MAVLINK_MSG_ID_VFR_HUD, "VFR_HUD", 4.0),
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED", 5.0),
        (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, "GPS_RAW_INT", 5.0),
        (mavlink.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION", 0.5),
        (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE", 1.0),
        (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME", 1.0),
    ],
)
def test_set_message_interval_rate_holds_within_10_percent(
    message_id: int, type_name: str, rate_hz: float
) -> None:
    h = make_harness()
    ack = h.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)
    assert ack.result == ACCEPTED
    h.clear()
    h.run_for(20.0)
    count = len(h.messages(type_name))
    assert count == pytest.approx(20.0 * rate_hz, rel=0.10)


def test_request_data_stream_sets_the_arduplane_groups() -> None:
    h = make_harness()
    h.send(h.gcs.request_data_stream_encode(1, 1, mavlink.MAV_DATA_STREAM_ALL, 10, 1))
    h.clear()
    h.run_for(10.0)
    for name in ("ATTITUDE", "GLOBAL_POSITION_INT", "VFR_HUD", "SYS_STATUS", "GPS_RAW_INT"):
        assert len(h.messages(name)) == pytest.approx(100, rel=0.10), name
    # times in the messages are simulated time since boot
    attitudes = h.messages("ATTITUDE")
    span_ms = attitudes[-1].time_boot_ms - attitudes[0].time_boot_ms
    assert span_ms == pytest.approx(9900, abs=40)
    h.send(h.gcs.request_data_stream_encode(1, 1, mavlink.MAV_DATA_STREAM_ALL, 0, 0))
    h.clear()
    h.run_for(2.0)
    assert not h.messages("ATTITUDE")


def test_telemetry_reports_the_aircraft_in_mavlink_units() -> None:
    h = make_harness()
    h.send(h.gcs.request_data_stream_encode(1, 1, mavlink.MAV_DATA_STREAM_ALL, 5, 1))
    h.run_for(2.0)
    s = h.states()[0]
    gpi = h.messages("GLOBAL_POSITION_INT")[-1]
    assert gpi.lat == round(math.degrees(s.latitude_rad) * 1e7)
    assert gpi.alt == pytest.approx(s.altitude_msl_m * 1000, abs=1)
    assert gpi.relative_alt == pytest.approx(0, abs=1000)
    assert gpi.vx == pytest.approx(s.velocity_ned_m_s[0] * 100, abs=1)
    hud = h.messages("VFR_HUD")[-1]
    assert hud.airspeed == pytest.approx(20.0, abs=0.01)
    local = h.messages("LOCAL_POSITION_NED")[-1]
    assert local.x == pytest.approx(20.0 * 2.0, rel=0.03)  # 2 s north at 20 m/s
    sys_status = h.messages("SYS_STATUS")[-1]
    assert sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    ext = h.messages("EXTENDED_SYS_STATE")[-1]
    assert ext.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    assert h.messages("GPS_RAW_INT")[-1].fix_type == mavlink.GPS_FIX_TYPE_3D_FIX


def test_system_time_and_timesync_report_simulated_time() -> None:
    h = make_harness()
    h.run_for(12.5)
    sync = [m for m in h.send(h.gcs.timesync_encode(0, 123456789)) if m.get_type() == "TIMESYNC"]
    assert len(sync) == 1
    assert sync[0].ts1 == 123456789
    assert sync[0].tc1 == pytest.approx(12.5e9, abs=2e7)
    ack = h.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME)
    assert ack.result == ACCEPTED
    st = h.messages("SYSTEM_TIME")[-1]
    assert st.time_boot_ms == pytest.approx(12500, abs=20)
    start_unix_us = h.endpoints[0].config.unix_time_at_start_s * 1e6
    assert st.time_unix_usec - start_unix_us == pytest.approx(12.5e6, abs=2e4)


def test_request_message_autopilot_version_acks_first() -> None:
    h = make_harness()
    replies = h.send(
        h.gcs.command_long_encode(
            1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, *([math.nan] * 6)
        )  # MAVSDK fills unused params with NaN: that must not be refused
    )
    types = [m.get_type() for m in replies]
    assert types == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert replies[0].result == ACCEPTED
    version = replies[1]
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.flight_sw_version >> 24 == 4
    assert h.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, 99999).result == FAILED


def test_unknown_command_is_unsupported_and_other_sysid_gets_nothing() -> None:
    h = make_harness()
    assert h.command_long(mavlink.MAV_CMD_DO_DIGICAM_CONTROL).result == UNSUPPORTED
    before = h.endpoints[0].counters.other_system
    replies = h.send(
        h.gcs.command_long_encode(7, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
    )
    assert replies == []
    assert h.endpoints[0].counters.other_system == before + 1
    assert h.endpoints[0].mode == PlaneMode.CRUISE


def test_modes_by_command_and_by_set_mode() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    assert h.endpoints[0].mode == PlaneMode.GUIDED
    replies = h.send(h.gcs.set_mode_encode(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12))
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    assert acks[0].command == mavlink.MAVLINK_MSG_ID_SET_MODE and acks[0].result == ACCEPTED
    assert h.endpoints[0].mode == PlaneMode.LOITER
    assert h.set_mode(PlaneMode.FBWA) == FAILED  # a Plane mode this endpoint does not fly
    assert h.set_mode(99) == FAILED
    assert h.set_mode(math.nan) == DENIED
    h.run_for(1.1)
    assert h.messages("HEARTBEAT")[-1].custom_mode == PlaneMode.LOITER


def test_arm_and_disarm_as_arduplane_in_flight() -> None:
    h = make_harness(start_armed=False)
    h.run_for(1.0)
    assert not h.messages("HEARTBEAT")[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert h.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert h.endpoints[0].armed
    assert h.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert h.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == FAILED
    assert h.endpoints[0].armed
    assert h.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196).result == ACCEPTED
    assert not h.endpoints[0].armed
    assert h.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, math.inf).result == DENIED


def test_roll_only_attitude_target_banks_then_times_out_to_loiter() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    bank_rad = math.radians(20.0)
    h.run_for(4.0, every_step=lambda: h.bank(bank_rad))
    roll = h.states()[0].roll_rad
    assert roll == pytest.approx(bank_rad, abs=math.radians(0.5))
    assert not h.endpoints[0].failsafe_active
    # forced roll times out after 3 s; until then the bank holds
    h.clear()
    h.run_for(2.9)
    assert h.states()[0].roll_rad == pytest.approx(bank_rad, abs=math.radians(0.5))
    assert not h.endpoints[0].failsafe_active
    h.run_for(0.2)
    assert h.endpoints[0].failsafe_active
    texts = [m.text for m in h.messages("STATUSTEXT")]
    assert any("loitering" in t for t in texts)
    h.run_for(3.0)
    assert h.states()[0].altitude_msl_m == pytest.approx(700.0, abs=0.5)
    assert h.states()[0].airspeed_m_s == pytest.approx(20.0, abs=0.1)
    # steering resumes when commands come back
    h.clear()
    h.run_for(3.0, every_step=lambda: h.bank(-bank_rad))
    assert not h.endpoints[0].failsafe_active
    assert h.states()[0].roll_rad == pytest.approx(-bank_rad, abs=math.radians(0.5))
    assert any("resumed" in m.text for m in h.messages("STATUSTEXT"))


def test_roll_is_clamped_to_the_roll_limit() -> None:
    h = make_harness()
    h.set_mode(PlaneMode.GUIDED)
    h.run_for(3.0, every_step=lambda: h.bank(math.radians(80)))
    limit = math.radians(h.endpoints[0].params["ROLL_LIMIT_DEG"])
    assert h.states()[0].roll_rad == pytest.approx(limit, abs=math.radians(0.5))


def test_attitude_target_outside_guided_is_ignored() -> None:
    h = make_harness()
    h.run_for(2.0, every_step=lambda: h.bank(math.radians(20)))
    assert h.states()[0].roll_rad == pytest.approx(0.0, abs=1e-9)
    assert h.endpoints[0].counters.steering_ignored == 100


def test_velocity_and_yaw_rate_set_airspeed_and_turn_rate() -> None:
    h = make_harness()
    h.set_mode(PlaneMode.GUIDED)
    h.run_for(8.0, every_step=lambda: h.velocity_yaw_rate((15.0, 16.0, 0.0), 0.2))
    assert h.states()[0].airspeed_m_s == pytest.approx(math.hypot(15, 16), abs=0.1)
    assert h.fleet.turn_rate_ned_rad_s[0] == pytest.approx(0.2, abs=0.005)
    # out-of-range speed is dropped, never reaching the vehicle
    rejected = h.endpoints[0].counters.steering_rejected
    h.velocity_yaw_rate((40.0, 0.0, 0.0), 0.2)
    h.velocity_yaw_rate((20.0, math.nan, 0.0), 0.2)
    h.velocity_yaw_rate((20.0, 0.0, 0.0), math.inf)
    assert h.endpoints[0].counters.steering_rejected == rejected + 3
    assert h.endpoints[0].command(h.now_s).airspeed_m_s == pytest.approx(math.hypot(15, 16))


@pytest.mark.parametrize("form", ["COMMAND_INT", "COMMAND_LONG"])
def test_guided_change_speed_as_arduplane(form: str) -> None:
    h = make_harness()

    def change_speed(speed_type: float, speed_m_s: float) -> int:
        if form == "COMMAND_INT":
            return int(h.command_int(GUIDED_CHANGE_SPEED, (speed_type, speed_m_s, 0, 0)).result)
        return int(h.command_long(GUIDED_CHANGE_SPEED, speed_type, speed_m_s).result)

    assert change_speed(0, 25) == FAILED  # not in GUIDED
    h.set_mode(PlaneMode.GUIDED)
    assert change_speed(1, 25) == DENIED  # ground speed
    assert change_speed(0, 31) == FAILED  # above AIRSPEED_MAX (30): FAILED in 4.5+
    assert change_speed(0, 11) == FAILED  # below AIRSPEED_MIN (12)
    assert change_speed(0, math.nan) == DENIED
    assert h.endpoints[0].command(h.now_s).airspeed_m_s == 20.0  # none reached the vehicle
    assert change_speed(0, 26) == ACCEPTED
    h.run_for(12.0, every_step=lambda: h.bank(0.0))
    assert h.states()[0].airspeed_m_s == pytest.approx(26.0, abs=0.05)


def test_guided_change_altitude_and_do_change_speed() -> None:
    h = make_harness()
    ack = h.command_int(GUIDED_CHANGE_ALTITUDE, z=750.0, frame=mavlink.MAV_FRAME_GLOBAL)
    assert ack.result == FAILED
    h.set_mode(PlaneMode.GUIDED)
    assert h.command_int(GUIDED_CHANGE_ALTITUDE, z=0.0).result == DENIED
    assert h.command_int(GUIDED_CHANGE_ALTITUDE, z=math.nan).result == DENIED
    assert h.command_int(GUIDED_CHANGE_ALTITUDE, z=750.0).result == ACCEPTED
    # relative to home, as a COMMAND_INT in the relative frame
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert h.command_int(GUIDED_CHANGE_ALTITUDE, z=40.0, frame=rel).result == ACCEPTED
    assert h.endpoints[0].command(h.now_s).altitude_msl_m == pytest.approx(740.0)
    h.run_for(30.0, every_step=lambda: h.bank(0.0))
    assert h.states()[0].altitude_msl_m == pytest.approx(740.0, abs=0.5)
    assert h.command_long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 24, -1).result == ACCEPTED
    assert h.command_long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 50, -1).result == FAILED
    assert h.command_long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, math.inf).result == DENIED
    h.run_for(12.0, every_step=lambda: h.bank(0.0))
    assert h.states()[0].airspeed_m_s == pytest.approx(24.0, abs=0.05)


def test_mode_change_resets_guided_targets() -> None:
    h = make_harness()
    h.set_mode(PlaneMode.GUIDED)
    assert h.command_int(GUIDED_CHANGE_SPEED, (0, 27, 0, 0)).result == ACCEPTED
    h.set_mode(PlaneMode.GUIDED)
    assert h.endpoints[0].command(h.now_s).airspeed_m_s == h.endpoints[0].params["AIRSPEED_CRUISE"]


def test_parameter_protocol() -> None:
    h = make_harness()
    values = [
        m for m in h.send(h.gcs.param_request_list_encode(1, 1)) if m.get_type() == "PARAM_VALUE"
    ]
    names = {m.param_id: m for m in values}
    for name in (
        "AIRSPEED_MIN",
        "AIRSPEED_MAX",
        "ROLL_LIMIT_DEG",
        "SYSID_THISMAV",
        "ADSB_LIST_RADIUS",
        "ADSB_RATE_HZ",
    ):
        assert name in names
        assert names[name].param_count == len(values)
    assert names["SYSID_THISMAV"].param_value == 1
    assert names["AIRSPEED_MAX"].param_value == 30
    read = h.send(h.gcs.param_request_read_encode(1, 1, b"AIRSPEED_MIN", -1))
    assert read[0].param_value == 12

    def param_set(name: bytes, value: float) -> float:
        replies = h.send(h.gcs.param_set_encode(1, 1, name, value, mavlink.MAV_PARAM_TYPE_REAL32))
        return float(next(m for m in replies if m.get_type() == "PARAM_VALUE").param_value)

    assert param_set(b"AIRSPEED_MAX", 28) == 28
    assert param_set(b"AIRSPEED_MAX", 45) == 28  # beyond the airframe: refused, value kept
    assert param_set(b"AIRSPEED_MIN", 29) == 12  # would exceed AIRSPEED_MAX
    assert param_set(b"AIRSPEED_MIN", math.nan) == 12
    assert param_set(b"SYSID_THISMAV", 9) == 1  # read-only
    assert param_set(b"ADSB_RATE_HZ", 2.0) == 2.0
    assert h.send(h.gcs.param_set_encode(1, 1, b"NO_SUCH", 1, 9)) == []
    assert h.endpoints[0].counters.params_refused == 5
    h.set_mode(PlaneMode.GUIDED)
    assert h.command_int(GUIDED_CHANGE_SPEED, (0, 29, 0, 0)).result == FAILED  # new limit


def test_mission_protocol_says_there_is_no_mission() -> None:
    h = make_harness()
    replies = h.send(h.gcs.mission_request_list_encode(1, 1, 0))
    assert [(m.get_type(), m.count) for m in replies] == [("MISSION_COUNT", 0)]
    assert replies[0].target_system == 255
    replies = h.send(h.gcs.mission_clear_all_encode(1, 1, 0))
    assert (
        replies[0].get_type() == "MISSION_ACK" and replies[0].type == mavlink.MAV_MISSION_ACCEPTED
    )
    replies = h.send(h.gcs.mission_count_encode(1, 1, 3, 0))
    assert replies[0].type == mavlink.MAV_MISSION_UNSUPPORTED


def test_adsb_reports_neighbours_in_range_at_the_per_target_rate() -> None:
    h = make_harness(n=4, spacing_m=400.0)
    for endpoint in h.endpoints:
        endpoint.params.set("ADSB_LIST_RADIUS", 1000.0)
    h.run_for(10.0)
    reports = h.messages("ADSB_VEHICLE", index=0)
    by_icao: dict[int, list[mavlink.MAVLink_message]] = {}
    for r in reports:
        by_icao.setdefault(r.ICAO_address, []).append(r)
    # aircraft 2 and 3 are 400 m and 800 m away, aircraft 4 at 1200 m is out of range
    assert sorted(by_icao) == [0xF00002, 0xF00003]
    for icao, items in by_icao.items():
        assert len(items) == pytest.approx(10, abs=1), icao  # 10 s at 1 Hz, ArduPilot's rate
    r = by_icao[0xF00002][-1]
    s = h.states()[1]
    assert r.emitter_type == 14
    # at most one report interval (1 s) and a tick old, at 20 m/s: 20.7 m, 1e-7 deg = 1.11 cm
    assert r.lat == pytest.approx(math.degrees(s.latitude_rad) * 1e7, abs=1900)
    assert r.altitude == pytest.approx(700_000, abs=1)
    assert r.hor_velocity == 2000 and r.heading == 0
    assert r.callsign == "UAV002"
    assert r.flags & mavlink.ADSB_FLAGS_VALID_COORDS and r.flags & mavlink.ADSB_FLAGS_VALID_VELOCITY


def test_adsb_position_noise_comes_from_the_generator() -> None:
    from mavlink_bridge.autopilot.adsb import AdsbConfig

    adsb = AdsbConfig(position_noise_m=5.0, rate_hz=5.0)  # 100 reports in 20 s
    h = make_harness(n=2, adsb=adsb, rng=np.random.default_rng(7))
    h.run_for(20.0)
    reports = h.messages("ADSB_VEHICLE", index=0)
    # compare to the true east offset of aircraft 2 (100 m, flying north in parallel)
    lon0 = math.radians(149.165230)
    east_m = [
        (math.radians(r.lon * 1e-7) - lon0) * 6_378_137.0 * math.cos(math.radians(-35.363261))
        for r in reports
    ]
    errors = np.array(east_m) - 100.0
    assert len(errors) == pytest.approx(100, abs=1)
    assert np.std(errors) == pytest.approx(5.0, rel=0.25)
    assert abs(np.mean(errors)) < 1.5


def test_position_target_z_moves_only_the_altitude_target_as_arduplane() -> None:
    h = make_harness()
    h.set_mode(PlaneMode.GUIDED)
    before = h.endpoints[0].command(h.now_s)
    mask = 0b1111_1111_1111 & ~4  # everything ignored but z
    h.send(
        h.gcs.set_position_target_local_ned_encode(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, -60.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    command = h.endpoints[0].command(h.now_s)
    assert command.altitude_msl_m == pytest.approx(760.0)  # home 700 m, z = -60 m (down)
    assert dataclasses.replace(command, altitude_msl_m=before.altitude_msl_m) == before


def test_get_message_interval_reports_the_current_rate() -> None:
    h = make_harness()
    h.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 40_000)
    ack_and_reply = h.send(
        h.gcs.command_long_encode(
            1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 30, 0, 0, 0, 0, 0, 0
        )
    )
    kinds = [m.get_type() for m in ack_and_reply if m.get_type() != "STATUSTEXT"]
    assert kinds == ["COMMAND_ACK", "MESSAGE_INTERVAL"]
    interval = next(m for m in ack_and_reply if m.get_type() == "MESSAGE_INTERVAL")
    assert interval.message_id == 30 and interval.interval_us == 40_000
    assert h.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 246, 1e5).result == FAILED
    assert h.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30.5, 1e5).result == DENIED


def test_guided_change_heading_turns_to_the_course_at_the_lateral_acceleration_limit() -> None:
    h = make_harness()
    heading = 43002
    assert h.command_long(heading, 0, 90, 5).result == FAILED  # not in GUIDED
    h.set_mode(PlaneMode.GUIDED)
    assert h.command_long(heading, 0, 360, 5).result == DENIED  # range is [0, 360)
    assert h.command_long(heading, 2, 90, 5).result == DENIED
    assert h.command_long(heading, 0, math.nan, 5).result == DENIED

    def steer() -> None:
        if round(h.now_s / h.step_s) % 50 == 0:  # repeated at 1 Hz
            assert h.command_long(heading, 0, 90, 4.0).result == ACCEPTED

    h.run_for(2.0, every_step=steer)
    # turning at the limit a_lat / V = 4 / 20 rad/s while far from the target
    assert h.fleet.turn_rate_ned_rad_s[0] == pytest.approx(0.2, rel=0.02)
    h.run_for(20.0, every_step=steer)
    assert math.degrees(h.states()[0].course_rad) == pytest.approx(90.0, abs=0.5)
    assert not h.endpoints[0].failsafe_active


def test_cruise_turns_back_to_the_course_it_was_entered_on() -> None:
    # Bug covered: CRUISE commanded a zero turn rate, so a gust's heading change stayed.
    h = make_harness()
    h.run_for(1.0)
    endpoint = h.endpoints[0]
    blown = dataclasses.replace(
        h.states()[0], yaw_rad=math.radians(10.0), velocity_ned_m_s=(
            20.0 * math.cos(math.radians(10.0)), 20.0 * math.sin(math.radians(10.0)), 0.0
        )
    )  # fmt: skip
    endpoint.tick(h.now_s, blown)
    # course 10 deg right of the start course (north): turn left at 0.5/s of the error
    turn = endpoint.command(h.now_s).turn_rate_ned_rad_s
    assert turn == pytest.approx(-0.5 * math.radians(10.0), abs=2.5e-4)
    # re-entering CRUISE locks the course of the moment
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    endpoint.tick(h.now_s, blown)
    assert h.set_mode(PlaneMode.CRUISE) == ACCEPTED
    assert endpoint.command(h.now_s).turn_rate_ned_rad_s == pytest.approx(0.0, abs=1e-12)

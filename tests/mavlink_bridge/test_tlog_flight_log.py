"""The flight-log decoder against the recorded flight and what its script did.

tests/data/j3cub-flight/ holds the logs of 6 JSBSim J3Cub behind the SITL endpoints, the
script's record of every command it sent (script.json) and the flight dynamics' own state
at 1 Hz (truth.json); see tests/data/record_flight.py.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.mission import load_mission
from mavlink_bridge.logs.flight_log import (
    MAV_CMD_GUIDED_CHANGE_SPEED,
    FlightLog,
    FlightLogError,
    decode_flight_log,
)
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import TlogFormatError, TlogWriter, scan_tlog

DATA = Path(__file__).resolve().parents[1] / "data" / "j3cub-flight"
TLOGS = sorted(DATA.glob("sysid*.tlog"))
SCRIPT: dict[str, Any] = json.loads((DATA / "script.json").read_text())
TRUTH: dict[str, Any] = json.loads((DATA / "truth.json").read_text())
DO_CHANGE_SPEED = 178


@pytest.fixture(scope="module")
def flight() -> FlightLog:
    return decode_flight_log(TLOGS)


def _sent(system_id: int, kind: str) -> list[dict[str, Any]]:
    return [s for s in SCRIPT["sent"] if s["sysid"] == system_id and s["kind"] == kind]


@pytest.mark.parametrize("path", TLOGS, ids=[p.name for p in TLOGS])
def test_mavlogdump_sees_what_the_decoder_sees(path: Path, flight: FlightLog) -> None:
    # pymavlink's own tool over each recorded link: the same message counts per type.
    dump = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--no-bad-data", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    counts = Counter(line.split()[2] for line in dump.stdout.splitlines() if line.strip())
    system_id = int(path.stem.removeprefix("sysid"))
    a = flight.aircraft[system_id]
    assert counts["GLOBAL_POSITION_INT"] == a.position.time_s.size > 300
    assert counts["ATTITUDE"] == a.attitude.time_s.size > 300
    assert counts["VFR_HUD"] == a.air_data.time_s.size > 150
    assert counts["SET_ATTITUDE_TARGET"] == a.bank_commands.time_s.size
    assert counts["SET_POSITION_TARGET_LOCAL_NED"] == a.velocity_commands.time_s.size
    assert counts["COMMAND_LONG"] + counts["COMMAND_INT"] >= a.speed_commands.time_s.size
    assert sum(counts.values()) == len(scan_tlog(path).records)


def test_one_aircraft_per_link_and_the_clocks_agree(flight: FlightLog) -> None:
    assert flight.system_ids == (1, 2, 3, 4, 5, 6)
    assert flight.damage == ()
    for system_id, a in flight.aircraft.items():
        assert a.sources == (DATA / f"sysid{system_id}.tlog",)
        # The SITL runner stamps its tlogs with Unix time = start + simulated time, and the
        # autopilot's boot clock is simulated time: the offset is the start, to the 1 ms
        # of time_boot_ms.
        offset = flight.log_epoch_unix_s + a.clock.offset_s - SCRIPT["unix_time_at_start_s"]
        assert np.all((offset >= -1e-6) & (offset <= 1.001e-3))
        boot = a.clock.to_boot_s(a.clock.log_time_s)
        np.testing.assert_allclose(a.clock.to_log_s(boot), a.clock.log_time_s, atol=1e-6)


def test_positions_match_the_flight_dynamics(flight: FlightLog) -> None:
    mission = load_mission(DATA / "mission.yaml")
    assert mission.aircraft is not None
    times = np.array([s["time_s"] for s in TRUTH["samples"]])
    truth = np.array([s["position_enu_m"] for s in TRUTH["samples"]])  # (T, n, 3)
    for system_id, a in flight.aircraft.items():
        enu = a.position.enu_m(mission.aircraft.origin)
        inside = (times > a.position.time_s[0]) & (times < a.position.time_s[-1])
        assert inside.sum() > 80
        for axis in range(3):
            decoded = np.interp(times[inside], a.position.time_s, enu[:, axis])
            # degE7 is 1 cm; time_boot_ms truncation 1 ms at 30 m/s is 3 cm
            np.testing.assert_allclose(decoded, truth[inside, system_id - 1, axis], atol=0.06)


@pytest.mark.parametrize("system_id", [1, 2, 3])
def test_commanded_banks_are_decoded_and_flown(flight: FlightLog, system_id: int) -> None:
    sent = _sent(system_id, "bank")
    a = flight.aircraft[system_id]
    cmd = a.bank_commands
    assert cmd.time_s.size == len(sent) > 100
    np.testing.assert_allclose(cmd.bank_rad, [s["bank_rad"] for s in sent], atol=1e-6)
    # received within a few 20 ms steps of being sent (simulated time)
    np.testing.assert_allclose(cmd.time_s, [s["time_s"] for s in sent], atol=0.05)
    # each bank held for > 8 s appears in roll within 1 deg once settled (8 s in)
    changes = [
        0,
        *(k for k in range(1, len(sent)) if sent[k]["bank_rad"] != sent[k - 1]["bank_rad"]),
    ]
    assert len(changes) == 3
    for k in changes:
        settled_s = cmd.time_s[k] + 8.0
        roll = np.interp(settled_s, a.attitude.time_s, a.attitude.roll_rad)
        assert roll == pytest.approx(cmd.bank_rad[k], abs=math.radians(1.0))
    assert a.velocity_commands.time_s.size == 0


@pytest.mark.parametrize("system_id", [4, 5, 6])
def test_velocity_commands_are_decoded_and_flown(flight: FlightLog, system_id: int) -> None:
    sent = _sent(system_id, "velocity")
    a = flight.aircraft[system_id]
    cmd = a.velocity_commands
    assert cmd.time_s.size == len(sent) > 100
    np.testing.assert_allclose(cmd.speed_m_s, [s["speed_m_s"] for s in sent], rtol=1e-6)
    np.testing.assert_allclose(cmd.yaw_rate_rad_s, [s["yaw_rate_rad_s"] for s in sent], atol=1e-7)
    np.testing.assert_allclose(cmd.time_s, [s["time_s"] for s in sent], atol=0.05)
    # the commanded yaw rate is the heading rate 10 s into each leg (< 0.005 rad/s off),
    # and the airspeed 12 s in (< 0.3 m/s)
    yaw = np.unwrap(a.attitude.yaw_rad)
    heading_rate = np.gradient(yaw, a.attitude.time_s)
    changes = [
        0,
        *(
            k
            for k in range(1, len(sent))
            if sent[k] != sent[k - 1] and sent[k]["yaw_rate_rad_s"] != sent[k - 1]["yaw_rate_rad_s"]
        ),
    ]
    assert len(changes) == 3
    for k in changes:
        t = cmd.time_s[k]
        rate = np.interp(t + 10.0, a.attitude.time_s, heading_rate)
        assert rate == pytest.approx(cmd.yaw_rate_rad_s[k], abs=0.005)
        airspeed = np.interp(t + 12.0, a.air_data.time_s, a.air_data.airspeed_m_s)
        assert airspeed == pytest.approx(cmd.speed_m_s[k], abs=0.3)
    assert a.bank_commands.time_s.size == 0


def test_speed_commands_and_their_results(flight: FlightLog) -> None:
    for system_id, kind, command in [
        (1, "guided_change_speed", MAV_CMD_GUIDED_CHANGE_SPEED),  # COMMAND_INT
        (2, "do_change_speed", DO_CHANGE_SPEED),  # COMMAND_LONG
        (3, "guided_change_speed", MAV_CMD_GUIDED_CHANGE_SPEED),
    ]:
        (sent,) = _sent(system_id, kind)
        cmd = flight.aircraft[system_id].speed_commands
        assert cmd.command.tolist() == [command]
        assert cmd.speed_m_s.tolist() == [sent["speed_m_s"]]
        assert cmd.accepted.tolist() == [True]
        assert cmd.time_s[0] == pytest.approx(sent["time_s"], abs=0.05)
        air = flight.aircraft[system_id].air_data
        later = np.interp(cmd.time_s[0] + 15.0, air.time_s, air.airspeed_m_s)
        assert later == pytest.approx(sent["speed_m_s"], abs=0.3)
    for system_id in (4, 5, 6):
        assert flight.aircraft[system_id].speed_commands.time_s.size == 0


def test_mode_changes(flight: FlightLog) -> None:
    for system_id, a in flight.aircraft.items():
        expected = [PlaneMode.CRUISE, PlaneMode.GUIDED]
        if system_id == 6:
            expected.append(PlaneMode.LOITER)
        assert a.modes.custom_mode.tolist() == [int(m) for m in expected]
        for entry in _sent(system_id, "mode"):
            # at the accepted command's ack (the script notes the time once it has the ack),
            # not at the next 1 Hz HEARTBEAT
            k = expected.index(PlaneMode[entry["mode"]])
            assert a.modes.time_s[k] == pytest.approx(entry["time_s"], abs=0.1)
            assert a.modes.mode_at(entry["time_s"] + 0.1) == expected[k]
            assert a.modes.mode_at(entry["time_s"] - 0.1) == expected[k - 1]


def test_decoding_a_damaged_copy_keeps_the_rest(tmp_path: Path) -> None:
    for path in TLOGS:
        shutil.copyfile(path, tmp_path / path.name)
    victim = tmp_path / "sysid4.tlog"
    records = scan_tlog(victim).records
    k = len(records) // 2
    data = bytearray(victim.read_bytes())
    data[records[k].offset_bytes + 20] ^= 0xFF
    victim.write_bytes(bytes(data[: records[-10].offset_bytes + 3]))
    copies = sorted(tmp_path.glob("*.tlog"))
    log = decode_flight_log(copies)
    assert [(d.path, d.offset_bytes) for d in log.damage] == [
        (victim, records[k].offset_bytes),
        (victim, records[-10].offset_bytes),
    ]
    golden = decode_flight_log(TLOGS)
    assert log.records == golden.records - 11
    lost = log.aircraft[4].position.time_s.size - golden.aircraft[4].position.time_s.size
    assert -3 <= lost <= 0
    assert log.aircraft[1].position.time_s.size == golden.aircraft[1].position.time_s.size
    with pytest.raises(TlogFormatError, match=rf"sysid4.tlog: byte {records[k].offset_bytes}:"):
        decode_flight_log(copies, strict=True)


def test_logs_without_telemetry_are_an_error(tmp_path: Path) -> None:
    empty = tmp_path / "sysid1.tlog"
    empty.write_bytes(b"")
    with pytest.raises(FlightLogError, match="no GLOBAL_POSITION_INT or ATTITUDE"):
        decode_flight_log([empty])
    with pytest.raises(FlightLogError, match="cannot read"):
        decode_flight_log([tmp_path / "missing.tlog"])


def _synthetic_log(path: Path) -> None:
    """A log written packet by packet with known values (autopilot 7, ground station 255)."""
    ap = mavlink.MAVLink(None, 7, 1)
    gcs = mavlink.MAVLink(None, 255, 190)
    unix_us = 1_767_225_600_000_000
    boot_ms = 2**32 - 1_500  # time_boot_ms wraps 1.5 s in
    with TlogWriter(path) as log:
        for k in range(5):
            t_ms = (boot_ms + 1000 * k) % 2**32
            stamp = unix_us + 1000 * (1000 * k + 3 * k)  # the log clock drifts 3 ms/s
            log.write(stamp, ap.heartbeat_encode(1, 3, 0, 15 if k >= 3 else 7, 4, 3).pack(ap))
            hdg = 65535 if k == 4 else 9000
            packet = ap.global_position_int_encode(
                t_ms, -353632610, 1491652300, 400_000, 0, 123, -250, 10, hdg
            ).pack(ap)
            log.write(stamp, packet)
            log.write(stamp, ap.attitude_encode(t_ms, 0.1, 0.0, -3.0, 0, 0, 0.05).pack(ap))
            q = [math.cos(0.2), math.sin(0.2), 0.0, 0.0]  # roll 0.4 rad
            # roll forced through the roll rate (198), and one using neither (ignored)
            bank = gcs.set_attitude_target_encode(0, 7, 1, 198, q, 0, 0, 0, 0.5).pack(gcs)
            log.write(stamp + 500_000, bank)
            ignored = gcs.set_attitude_target_encode(0, 7, 1, 129, q, 0, 0, 0, 0.5).pack(gcs)
            log.write(stamp + 500_000, ignored)
        # broadcast velocity form; one in a global frame (not taken by the autopilot)
        vel = gcs.set_position_target_local_ned_encode(
            0, 0, 0, mavlink.MAV_FRAME_LOCAL_NED, 1479, 0, 0, 0, 0, 30, 0, 0, 0, 0, 0, -0.1
        ).pack(gcs)
        log.write(unix_us + 4_000_000, vel)
        glob = gcs.set_position_target_local_ned_encode(
            0, 7, 1, mavlink.MAV_FRAME_GLOBAL, 1479, 0, 0, 0, 0, 30, 0, 0, 0, 0, 0, -0.1
        ).pack(gcs)
        log.write(unix_us + 4_000_000, glob)


def test_synthetic_log_decodes_to_si_on_the_boot_clock(tmp_path: Path) -> None:
    path = tmp_path / "synthetic.tlog"
    _synthetic_log(path)
    (a,) = decode_flight_log([path]).aircraft.values()
    assert a.system_id == 7
    p = a.position
    # the boot clock is unwrapped: 1 s steps across the uint32 wrap
    np.testing.assert_allclose(np.diff(p.time_s), 1.0)
    assert p.time_s[0] == pytest.approx((2**32 - 1_500) / 1000.0)
    np.testing.assert_allclose(p.latitude_rad, math.radians(-35.363261), rtol=1e-12)
    np.testing.assert_allclose(p.altitude_msl_m, 400.0)
    np.testing.assert_allclose(p.velocity_ned_m_s, [[1.23, -2.5, 0.1]] * 5)
    np.testing.assert_allclose(p.heading_rad[:4], math.pi / 2)
    assert math.isnan(p.heading_rad[4])
    np.testing.assert_allclose(a.attitude.yaw_rate_rad_s, 0.05, rtol=1e-6)
    # commands half-way between telemetry: boot time from the drifting offset, interpolated
    b = a.bank_commands
    assert b.time_s.size == 5
    np.testing.assert_allclose(b.bank_rad, 0.4, atol=1e-6)
    # telemetry k is logged at 1.003 k s, boot k s: 0.5 s after it the offset has moved
    # 0.5 / 1.003 of 3 ms, so the command is 0.5 - 0.0015 / 1.003 s after it on boot time
    expected = 0.5 - 0.0015 / 1.003
    np.testing.assert_allclose(b.time_s[:4] - p.time_s[:4], expected, atol=1e-6)
    # beyond the last telemetry, at the fitted rate too (issue 9: the offset was held, so
    # autopilot time ran with the tlog clock past a log's end)
    assert b.time_s[4] - p.time_s[4] == pytest.approx(0.5 / 1.003, abs=1e-6)
    v = a.velocity_commands
    assert v.time_s.size == 1
    np.testing.assert_allclose(v.speed_m_s, 30.0, rtol=1e-6)
    assert a.modes.custom_mode.tolist() == [7, 15]
    assert a.modes.time_s[1] == pytest.approx(p.time_s[3])


RUN = Path(__file__).resolve().parents[1] / "data" / "j3cub-run"


def test_two_logs_of_a_restarted_node_merge_in_autopilot_time_order(tmp_path: Path) -> None:
    # Issue 9: a restarted node leaves two tlogs of one aircraft; read in name order (the
    # later one first here) they were not merged in time order, so the mode changes came
    # out of order and --from-guided started at the restart.
    records = scan_tlog(RUN / "guide" / "guide-agent0.tlog").records
    n = len(records)
    first, second = records[: n // 2], records[n // 2 + n // 10 :]  # the node down between
    for name, part in (("b-first.tlog", first), ("a-restarted.tlog", second)):
        with TlogWriter(tmp_path / name) as writer:
            for r in part:
                writer.write(r.timestamp_us, r.packet)
    whole = decode_flight_log([RUN / "guide" / "guide-agent0.tlog"]).aircraft[1]
    log = decode_flight_log(sorted(tmp_path.glob("*.tlog")))
    merged = log.aircraft[1]
    assert merged.boots == 1 and log.duplicates == 0
    assert np.all(np.diff(merged.position.time_s) > 0)
    assert set(merged.position.time_s) <= set(whole.position.time_s)
    assert merged.modes.custom_mode.tolist() == [PlaneMode.CRUISE, PlaneMode.GUIDED]
    # placed by their stamps through a clock fit over the half the file each part holds,
    # not over the whole file: the same to the jitter the fits average (a few ms of wall
    # time, the node's log of a simulator at 10x)
    np.testing.assert_allclose(merged.modes.time_s, whole.modes.time_s, rtol=0, atol=0.05)
    assert np.all(np.diff(merged.bank_commands.time_s) >= 0)


def test_the_endpoint_and_the_node_logging_one_link_count_each_packet_once() -> None:
    # Two programs stamping with different clocks (the endpoint with simulated time at
    # 10x, the node with the wall clock): each is put on the autopilot clock by its own
    # stamps, and what both logged is used once.
    alone = decode_flight_log([RUN / "sysid1.tlog"]).aircraft[1]
    log = decode_flight_log([RUN / "guide" / "guide-agent0.tlog", RUN / "sysid1.tlog"])
    both = log.aircraft[1]
    assert log.duplicates > 1000 and both.boots == 1
    np.testing.assert_array_equal(both.position.time_s, alone.position.time_s)
    for track in ("air_data", "bank_commands", "speed_commands", "modes"):
        t_alone, t_both = getattr(alone, track).time_s, getattr(both, track).time_s
        assert t_both.size == t_alone.size, track
        # the node logs a packet when it sends or receives it, the endpoint when it
        # receives or sends it: the same packet, one link delay apart. At 10x a delay of
        # 50 ms of wall time (a loaded machine when the run was recorded) is 0.5 s here.
        np.testing.assert_allclose(t_both, t_alone, atol=0.5, err_msg=track)


def _rebooting_log(path: Path) -> None:
    """Autopilot 3 at 1 Hz: boot 100..104 s in CRUISE, then a reboot (boot 0.5..3.5 s in
    GUIDED), the tlog stamped on without a break except 2 s of silence at the reboot."""
    ap = mavlink.MAVLink(None, 3, 1)
    unix_us = 1_767_225_600_000_000
    rows = [(k, 100_000 + 1000 * k, 7) for k in range(5)]
    rows += [(6 + k, 500 + 1000 * k, 15) for k in range(4)]
    with TlogWriter(path) as log:
        for stamp_s, boot_ms, mode in rows:
            stamp = unix_us + 1_000_000 * stamp_s
            for message in (
                ap.heartbeat_encode(1, 3, 0, mode, 4, 3),
                ap.global_position_int_encode(boot_ms, 0, 0, 400_000, 0, 0, 0, 0, 0),
            ):
                log.write(stamp, message.pack(ap))
                ap.seq = (ap.seq + 1) % 256


def test_a_reboot_starts_a_new_boot_that_follows_the_old_one(tmp_path: Path) -> None:
    _rebooting_log(tmp_path / "reboot.tlog")
    (a,) = decode_flight_log([tmp_path / "reboot.tlog"]).aircraft.values()
    assert a.boots == 2
    t = a.position.time_s
    # the first boot keeps its own clock; the second follows after the 2 s of tlog silence
    np.testing.assert_allclose(t[:5], [100, 101, 102, 103, 104])
    np.testing.assert_allclose(t[5:], [106, 107, 108, 109])
    assert a.modes.custom_mode.tolist() == [PlaneMode.CRUISE, PlaneMode.GUIDED]
    assert a.modes.time_s[1] == pytest.approx(106)

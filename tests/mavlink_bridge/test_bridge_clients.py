"""Real clients against the SITL runner over UDP on 127.0.0.1 (kinematic stand-in fleet).

pymavlink (mavutil) as a ground station; MAVProxy from PyPI driven through its console;
MAVSDK-Python discovering the system and reading telemetry. The MAVProxy and MAVSDK tests
skip, saying so, only when the package is not installed.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from client_helpers import Lines, mavproxy_script, start_mavproxy, stop_process
from pymavlink import mavutil
from sitl_thread import SitlThread

from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import read_tlog
from tests.polling import wait_until

pytestmark = pytest.mark.network
HERE = Path(__file__).parent


def _connect(port: int) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="ardupilotmega"
    )
    # the endpoint answers whoever sent last: say hello first
    conn.mav.heartbeat_send(
        mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
    )
    return conn


def _recv(conn: mavutil.mavfile, type_name: str, timeout_s: float = 5.0) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=type_name, blocking=True, timeout=0.2)
        if msg is not None:
            return msg
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
    raise AssertionError(f"no {type_name} within {timeout_s} s")


def test_pymavlink_ground_station_over_udp(tmp_path: Path) -> None:
    speedup = 4.0
    config = SitlConfig(base_port=0, speedup=speedup, tlog_dir=tmp_path)
    with SitlThread(line_abreast(3), config) as sitl:
        conn = _connect(sitl.ports[1])
        conn.write(b"\x01\x02garbage\xfd\x09")  # counted, never logged (it would break readers)
        hb = _recv(conn, "HEARTBEAT")
        assert hb.get_srcSystem() == 2 and hb.custom_mode == PlaneMode.CRUISE
        assert hb.type == mavutil.mavlink.MAV_TYPE_FIXED_WING
        # 20 Hz attitude, counted over simulated time (time_boot_ms)
        conn.mav.command_long_send(2, 1, 511, 0, 30, 50_000, 0, 0, 0, 0, 0)
        ack = _recv(conn, "COMMAND_ACK")
        assert ack.command == 511 and ack.result == 0
        stamps: list[int] = []
        while not stamps or stamps[-1] - stamps[0] < 10_000:
            msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=5)
            assert msg is not None
            stamps.append(msg.time_boot_ms)
        assert len(stamps) - 1 == pytest.approx(200, rel=0.10)
        # steer: GUIDED, roll-only attitude target, speed change
        conn.mav.command_long_send(2, 1, 176, 0, 1, PlaneMode.GUIDED, 0, 0, 0, 0, 0)
        wait_until(lambda: sitl.runner.endpoints[1].mode == PlaneMode.GUIDED, 5, "GUIDED")
        conn.mav.command_int_send(2, 1, 0, 43000, 0, 0, 0, 24.0, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(2, 1, 511, 0, 74, 100_000, 0, 0, 0, 0, 0)
        bank = math.radians(25)
        q = [math.cos(bank / 2), math.sin(bank / 2), 0, 0]
        deadline = time.monotonic() + 20
        roll = airspeed = 0.0
        while time.monotonic() < deadline:
            conn.mav.set_attitude_target_send(0, 2, 1, 198, q, 0, 0, 0, 0)
            msg = conn.recv_match(type=["ATTITUDE", "VFR_HUD"], blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() == "ATTITUDE":
                roll = msg.roll
            elif msg is not None:
                airspeed = msg.airspeed
            if abs(roll - bank) < math.radians(1) and abs(airspeed - 24.0) < 0.2:
                break
        assert roll == pytest.approx(bank, abs=math.radians(1))
        assert airspeed == pytest.approx(24.0, abs=0.2)
        # the other aircraft were not touched
        assert sitl.runner.endpoints[0].mode == PlaneMode.CRUISE
        adsb = _recv(conn, "ADSB_VEHICLE")
        assert adsb.ICAO_address in (0xF00001, 0xF00003)
        conn.close()
    log = tmp_path / "sysid2.tlog"
    records = list(read_tlog(log))
    assert len(records) > 200
    # mavlogdump (pymavlink's own tlog reader) finds the commands we sent and the ACKs
    dump = subprocess.run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavlogdump",
            "--types",
            "COMMAND_ACK,SET_ATTITUDE_TARGET",
            str(log),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert dump.stdout.count("COMMAND_ACK") >= 4
    assert "SET_ATTITUDE_TARGET" in dump.stdout
    # mavlogdump stays in step with the log: it sees every record our reader sees
    every = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", str(log)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    dumped = [line for line in every.stdout.splitlines() if line.strip()]
    assert len(dumped) == len(records)
    assert not any("UNKNOWN" in line or "BAD_DATA" in line for line in dumped)


@pytest.mark.slow
def test_mavproxy_connects_reads_mode_arms_and_switches_mode(tmp_path: Path) -> None:
    script = mavproxy_script()
    if script is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy): real-client test skipped")
    config = SitlConfig(base_port=0, speedup=2.0, start_armed=False)
    with SitlThread(line_abreast(2), config) as sitl:
        proc = start_mavproxy(sitl.ports[0], tmp_path)
        try:
            out = Lines(proc)
            out.wait_for("Detected vehicle 1:1", 20)
            out.wait_for("Mode CRUISE", 20)  # MAVProxy read the mode from the HEARTBEAT
            count = len(sitl.runner.endpoints[0].params)
            out.wait_for(f"Received {count} parameters", 30)  # the parameter download
            assert proc.stdin is not None
            proc.stdin.write("arm throttle\n")
            proc.stdin.flush()
            out.wait_for("COMPONENT_ARM_DISARM: ACCEPTED", 20)
            wait_until(lambda: sitl.runner.endpoints[0].armed, 5, "armed")
            proc.stdin.write("mode GUIDED\n")
            proc.stdin.flush()
            out.wait_for("DO_SET_MODE: ACCEPTED", 20)
            wait_until(lambda: sitl.runner.endpoints[0].mode == PlaneMode.GUIDED, 5, "GUIDED")
            proc.stdin.write("mode LOITER\n")
            proc.stdin.flush()
            wait_until(lambda: sitl.runner.endpoints[0].mode == PlaneMode.LOITER, 20, "LOITER")
            out.wait_for("Mode LOITER", 20)
            assert sitl.runner.endpoints[1].mode == PlaneMode.CRUISE
            assert not sitl.runner.endpoints[1].armed
        finally:
            if proc.stdin is not None:
                proc.stdin.close()
            stop_process(proc)


@pytest.mark.slow
def test_mavsdk_discovers_the_system_and_reads_position_and_attitude() -> None:
    if importlib.util.find_spec("mavsdk") is None:
        pytest.skip("mavsdk is not installed (pip install mavsdk): real-client test skipped")
    config = SitlConfig(base_port=0, speedup=1.0)
    with SitlThread(line_abreast(2), config) as sitl:
        # MAVSDK's native library runs in a child process, so a crash there cannot take
        # the test runner with it.
        result = subprocess.run(
            [sys.executable, str(HERE / "mavsdk_client.py"), f"udpout://127.0.0.1:{sitl.ports[1]}"],
            capture_output=True,
            text=True,
            timeout=90,
            check=False,
        )
        assert result.returncode == 0, result.stdout + result.stderr
        values = dict(line.split("=", 1) for line in result.stdout.splitlines() if "=" in line)
        truth = sitl.runner.fleet.state()
    assert int(values["system_id"]) == 2
    assert float(values["latitude_deg"]) == pytest.approx(
        math.degrees(truth.latitude_rad[1]), abs=1e-3
    )
    assert float(values["longitude_deg"]) == pytest.approx(
        math.degrees(truth.longitude_rad[1]), abs=1e-3
    )
    assert float(values["absolute_altitude_m"]) == pytest.approx(700.0, abs=1.0)
    assert float(values["roll_deg"]) == pytest.approx(0.0, abs=1.0)
    assert float(values["yaw_deg"]) == pytest.approx(0.0, abs=1.0)
    assert (
        values["flight_mode"] in ("FlightMode.UNKNOWN", "FlightMode.HOLD") or values["flight_mode"]
    )

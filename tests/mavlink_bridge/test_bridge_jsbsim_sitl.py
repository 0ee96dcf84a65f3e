"""``formation sitl`` with the REAL JSBSim fleet of missions/j3cub-triangle.yaml, over UDP.

One ``formation sitl`` process (6 J3Cub, sped up) serves the whole module; each test flies
its own aircraft, so they do not disturb each other: agent 0 roll-only SET_ATTITUDE_TARGET,
agent 1 SET_POSITION_TARGET_LOCAL_NED velocity + yaw rate, agent 2 GUIDED_CHANGE_SPEED,
agent 3 the 3 s failsafe, agent 5 hears the others over ADS-B and is read by MAVSDK,
agent 4 is driven by MAVProxy. pymavlink is the ground station. Every response is timed
in simulated time (the endpoint's time_boot_ms), never by the wall clock, so a loaded
machine slows the test but does not change what it measures; wall-clock limits only
bound how long a broken run can hang.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from client_helpers import Lines, mavproxy_script, start_mavproxy, stop_process
from pymavlink import mavutil

from mavlink_bridge.wire.messages import ICAO_ADDRESS_BASE
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import read_tlog

pytestmark = [pytest.mark.network, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
SPEEDUP = 6.0
GRAVITY_M_S2 = 9.80665
START_SPEED_M_S = 30.0  # the mission's speed c
START_ALTITUDE_M = 400.0
START_HEADINGS_DEG = (74.4, 37.9, 61.1, 86.4, 106.7, 134.2)
ORIGIN_DEG = (-35.363261, 149.165230)
ANNOUNCEMENT = re.compile(r"^agent (\d+) sysid (\d+) udpout:127\.0\.0\.1:(\d+)$")
HERE = Path(__file__).parent


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO))


def _sitl_command(*extra: str) -> list[str]:
    return [sys.executable, "-m", "formation_cli.main", "sitl", str(MISSION), *extra]


@dataclass
class FormationSitl:
    """A running ``formation sitl`` process and what it announced."""

    proc: subprocess.Popen[str]
    lines: list[str]
    ports: list[int]
    tlog_dir: Path


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FormationSitl]:
    tlog_dir = tmp_path_factory.mktemp("jsbsim-sitl-tlogs")
    stderr = (tlog_dir.parent / "formation-sitl.stderr").open("w")
    proc = subprocess.Popen(
        _sitl_command(
            "--base-port",
            "0",
            "--speedup",
            str(SPEEDUP),
            "--tlog-dir",
            str(tlog_dir),
            "--adsb-radius-m",
            "20000",
        ),
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
        cwd=REPO,
        env=_env(),
    )
    try:
        out = Lines(proc, name="formation sitl")
        out.wait_for("ready", 90)
        lines = [line.rstrip("\n") for line in out.seen]
        ports = [int(m.group(3)) for m in map(ANNOUNCEMENT.match, lines) if m is not None]
        yield FormationSitl(proc, lines, ports, tlog_dir)
    finally:
        stop_process(proc)
        stderr.close()


@dataclass
class Sample:
    time_s: float
    """Simulated time since boot (ATTITUDE.time_boot_ms), s."""
    roll_rad: float
    yaw_rad: float
    airspeed_m_s: float
    altitude_m: float


@dataclass
class GroundStation:
    """pymavlink ground station on one aircraft, clocked by the aircraft's time_boot_ms."""

    conn: mavutil.mavfile
    system_id: int
    samples: list[Sample] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    messages: list[Any] = field(default_factory=list)
    keep: tuple[str, ...] = ()
    _airspeed_m_s: float = math.nan
    _altitude_m: float = math.nan

    @property
    def now_s(self) -> float:
        return self.samples[-1].time_s if self.samples else math.nan

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "ATTITUDE":
            self.samples.append(
                Sample(
                    msg.time_boot_ms / 1000.0,
                    msg.roll,
                    msg.yaw,
                    self._airspeed_m_s,
                    self._altitude_m,
                )
            )
        elif kind == "VFR_HUD":
            self._airspeed_m_s = msg.airspeed
            self._altitude_m = msg.alt
        elif kind == "STATUSTEXT":
            self.texts.append((self.now_s, msg.text))
        if kind in self.keep:
            self.messages.append(msg)

    def pump(self, timeout_s: float = 0.05) -> Any:
        # (recv_match with timeout 0 returns before reading anything: no timeout then)
        if timeout_s > 0:
            msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        else:
            msg = self.conn.recv_match(blocking=False)
        if msg is not None and msg.get_srcSystem() == self.system_id:
            self._handle(msg)
            return msg
        return None

    def wait(self, condition: Callable[[Any], bool], what: str, timeout_s: float = 20.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.pump()
            if msg is not None and condition(msg):
                return msg
        raise AssertionError(f"sysid {self.system_id}: no {what} within {timeout_s} s")

    def command_long(self, command: int, *params: float) -> int:
        padded = [float(p) for p in params] + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.system_id, 1, command, 0, *padded)
        ack = self.wait(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
            f"COMMAND_ACK for {command}",
        )
        return int(ack.result)

    def command_int(self, command: int, *params: float) -> int:
        p = [float(v) for v in params] + [0.0] * (4 - len(params))
        self.conn.mav.command_int_send(self.system_id, 1, 0, command, 0, 0, *p, 0, 0, 0.0)
        ack = self.wait(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
            f"COMMAND_ACK for {command}",
        )
        return int(ack.result)

    def fly(
        self,
        duration_s: float,
        steer: Callable[[], None] | None = None,
        rate_hz: float = 10.0,
        wall_timeout_s: float = 60.0,
    ) -> None:
        """Receive for ``duration_s`` simulated seconds, calling ``steer`` at ``rate_hz``."""
        self.wait(lambda m: m.get_type() == "ATTITUDE", "ATTITUDE")
        end_s = self.now_s + duration_s
        next_s = self.now_s
        deadline = time.monotonic() + wall_timeout_s
        while self.now_s < end_s:
            if time.monotonic() > deadline:
                raise AssertionError(f"sysid {self.system_id}: simulated time stalled")
            if steer is not None and self.now_s >= next_s:
                steer()
                next_s = self.now_s + 1.0 / rate_hz
            self.pump(0.01)

    def since(self, start_s: float) -> list[Sample]:
        return [s for s in self.samples if s.time_s >= start_s and math.isfinite(s.airspeed_m_s)]

    def bank_rad(self, roll_rad: float) -> None:
        q = [math.cos(roll_rad / 2), math.sin(roll_rad / 2), 0.0, 0.0]
        self.conn.mav.set_attitude_target_send(0, self.system_id, 1, 198, q, 0, 0, 0, 0)

    def velocity_yaw_rate(self, north_m_s: float, east_m_s: float, yaw_rate_rad_s: float) -> None:
        mask = 1 | 2 | 4 | 64 | 128 | 256 | 1024  # only velocity and yaw rate used
        self.conn.mav.set_position_target_local_ned_send(
            0, self.system_id, 1, 1, mask, 0, 0, 0, north_m_s, east_m_s, 0, 0, 0, 0, 0,
            yaw_rate_rad_s,
        )  # fmt: skip


def _ground_station(port: int, system_id: int, keep: tuple[str, ...] = ()) -> GroundStation:
    conn = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="ardupilotmega"
    )
    gcs = GroundStation(conn, system_id, keep=keep)
    conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # the endpoint answers whoever sent last
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT", "HEARTBEAT")
    for message_id, rate_hz in ((30, 20.0), (74, 10.0)):  # ATTITUDE, VFR_HUD
        assert gcs.command_long(511, message_id, 1e6 / rate_hz) == 0  # SET_MESSAGE_INTERVAL
    return gcs


def _turn_rate_rad_s(samples: list[Sample]) -> float:
    """Least-squares slope of the unwrapped heading, rad/s."""
    t = np.array([s.time_s for s in samples])
    yaw = np.unwrap([s.yaw_rad for s in samples])
    return float(np.polyfit(t, yaw, 1)[0])


def _first_time(samples: list[Sample], condition: Callable[[Sample], bool]) -> float:
    return next((s.time_s for s in samples if condition(s)), math.inf)


def _guided(gcs: GroundStation) -> None:
    assert gcs.command_long(176, 1, PlaneMode.GUIDED) == 0  # MAV_CMD_DO_SET_MODE


def test_announces_every_agent_with_its_sysid_and_port_then_ready(sitl: FormationSitl) -> None:
    *agents, last = sitl.lines
    assert last == "ready"
    assert len(agents) == 6
    for index, line in enumerate(agents):
        match = ANNOUNCEMENT.match(line)
        assert match is not None, line
        assert int(match.group(1)) == index and int(match.group(2)) == index + 1
    assert len(set(sitl.ports)) == 6


def test_starts_airborne_in_cruise_holding_heading_altitude_and_speed(
    sitl: FormationSitl,
) -> None:
    gcs = _ground_station(sitl.ports[0], 1)
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", "HEARTBEAT")
    assert hb.custom_mode == PlaneMode.CRUISE
    assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    gcs.fly(3.0)
    held = gcs.since(gcs.now_s - 3.0)
    assert [s.airspeed_m_s for s in held] == pytest.approx([START_SPEED_M_S] * len(held), abs=0.5)
    assert [s.altitude_m for s in held] == pytest.approx([START_ALTITUDE_M] * len(held), abs=1.0)
    heading = math.radians(START_HEADINGS_DEG[0])
    assert all(abs(math.remainder(s.yaw_rad - heading, 2 * math.pi)) < 0.02 for s in held)
    gcs.conn.close()


def test_roll_only_attitude_target_banks_and_turns_the_jsbsim_aircraft(
    sitl: FormationSitl,
) -> None:
    gcs = _ground_station(sitl.ports[0], 1)
    _guided(gcs)
    bank = math.radians(20.0)
    gcs.fly(0.5)
    start_s = gcs.now_s
    gcs.fly(9.0, lambda: gcs.bank_rad(bank))
    flown = gcs.since(start_s)
    # the bank is reached within a few simulated seconds (bank rate limit 20 deg/s)
    reached_s = _first_time(flown, lambda s: abs(s.roll_rad - bank) < math.radians(1.5))
    assert reached_s - start_s < 3.0
    steady = gcs.since(gcs.now_s - 4.0)
    roll = np.mean([s.roll_rad for s in steady])
    airspeed = np.mean([s.airspeed_m_s for s in steady])
    assert math.degrees(roll) == pytest.approx(20.0, abs=1.0)
    # a coordinated turn at that bank: heading rate g tan(phi) / V
    expected = GRAVITY_M_S2 * math.tan(roll) / airspeed
    assert _turn_rate_rad_s(steady) == pytest.approx(expected, rel=0.08)
    # pitch and throttle stay with the autopilot: speed and altitude held
    assert airspeed == pytest.approx(START_SPEED_M_S, abs=1.0)
    assert [s.altitude_m for s in steady] == pytest.approx(
        [START_ALTITUDE_M] * len(steady), abs=3.0
    )
    gcs.conn.close()


def test_velocity_and_yaw_rate_target_sets_airspeed_and_turn_rate(sitl: FormationSitl) -> None:
    gcs = _ground_station(sitl.ports[1], 2)
    _guided(gcs)
    speed, yaw_rate = 33.0, -0.10  # a left turn, 3 m/s faster
    gcs.fly(0.5)
    start_s = gcs.now_s
    gcs.fly(14.0, lambda: gcs.velocity_yaw_rate(speed * 0.6, speed * 0.8, yaw_rate))
    flown = gcs.since(start_s)
    # airspeed ramps at the envelope's 0.6 m/s^2: 3 m/s take 5 s, then settle
    reached_s = _first_time(flown, lambda s: abs(s.airspeed_m_s - speed) < 0.7)
    assert reached_s - start_s < 10.0
    steady = gcs.since(gcs.now_s - 3.0)
    airspeed = np.mean([s.airspeed_m_s for s in steady])
    assert airspeed == pytest.approx(speed, abs=0.6)
    assert _turn_rate_rad_s(steady) == pytest.approx(yaw_rate, rel=0.10)
    bank = math.atan(airspeed * yaw_rate / GRAVITY_M_S2)
    assert np.mean([s.roll_rad for s in steady]) == pytest.approx(bank, abs=math.radians(2.0))
    # the turn rate itself responds within a few seconds
    early = [s for s in flown if s.time_s <= start_s + 4.0]
    later = [s for s in early if s.time_s >= start_s + 2.5]
    assert _turn_rate_rad_s(later) == pytest.approx(yaw_rate, rel=0.2)
    gcs.conn.close()


def test_guided_change_speed_as_arduplane_with_a_forced_roll(sitl: FormationSitl) -> None:
    gcs = _ground_station(sitl.ports[2], 3)
    assert gcs.command_int(43000, 0, 34.0) == mavutil.mavlink.MAV_RESULT_FAILED  # not GUIDED
    _guided(gcs)
    assert gcs.command_int(43000, 1, 34.0) == mavutil.mavlink.MAV_RESULT_DENIED  # groundspeed
    assert gcs.command_int(43000, 0, 40.0) == mavutil.mavlink.MAV_RESULT_FAILED  # > AIRSPEED_MAX
    assert gcs.command_int(43000, 0, 23.0) == mavutil.mavlink.MAV_RESULT_FAILED  # < AIRSPEED_MIN
    bank = math.radians(-15.0)
    gcs.fly(0.5, lambda: gcs.bank_rad(bank))
    assert gcs.command_int(43000, 0, 34.0) == mavutil.mavlink.MAV_RESULT_ACCEPTED
    start_s = gcs.now_s
    gcs.fly(14.0, lambda: gcs.bank_rad(bank))
    flown = gcs.since(start_s)
    reached_s = _first_time(flown, lambda s: abs(s.airspeed_m_s - 34.0) < 0.7)
    assert reached_s - start_s < 10.0
    steady = gcs.since(gcs.now_s - 3.0)
    airspeed = np.mean([s.airspeed_m_s for s in steady])
    roll = np.mean([s.roll_rad for s in steady])
    assert airspeed == pytest.approx(34.0, abs=0.6)
    assert math.degrees(roll) == pytest.approx(-15.0, abs=1.0)
    assert _turn_rate_rad_s(steady) == pytest.approx(
        GRAVITY_M_S2 * math.tan(roll) / airspeed, rel=0.08
    )
    gcs.conn.close()


def test_three_seconds_without_steering_in_guided_loiter_then_steering_resumes(
    sitl: FormationSitl,
) -> None:
    gcs = _ground_station(sitl.ports[3], 4)
    _guided(gcs)
    gcs.fly(3.0, lambda: gcs.bank_rad(math.radians(10.0)))
    gcs.bank_rad(math.radians(10.0))
    last_command_s = gcs.now_s
    gcs.wait(
        lambda m: m.get_type() == "STATUSTEXT" and "loitering" in m.text,
        "failsafe STATUSTEXT",
    )
    # 3 s of simulated time (time_boot_ms comes at 20 Hz, the command 1 step after sending)
    assert gcs.now_s - last_command_s == pytest.approx(3.0, abs=0.2)
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", "HEARTBEAT")
    assert hb.system_status == mavutil.mavlink.MAV_STATE_CRITICAL
    assert hb.custom_mode == PlaneMode.GUIDED
    # As ArduPlane: back to the GUIDED destination (where GUIDED was engaged, about 180 m
    # behind), then round it at WP_LOITER_RAD, the circle the J3Cub can fly (its
    # 0.15 rad/s at 30 m/s: 200 m)
    gcs.fly(60.0)
    steady = gcs.since(gcs.now_s - 4.0)
    gcs.conn.mav.param_request_read_send(4, 1, b"WP_LOITER_RAD", -1)
    radius = gcs.wait(
        lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "WP_LOITER_RAD",
        "PARAM_VALUE WP_LOITER_RAD",
    ).param_value
    assert radius == 200.0
    assert _turn_rate_rad_s(steady) == pytest.approx(START_SPEED_M_S / radius, rel=0.08)
    airspeed = [s.airspeed_m_s for s in steady]
    assert airspeed == pytest.approx([START_SPEED_M_S] * len(steady), abs=1.0)
    assert [s.altitude_m for s in steady] == pytest.approx(
        [START_ALTITUDE_M] * len(steady), abs=3.0
    )
    start_s = gcs.now_s
    gcs.fly(4.0, lambda: gcs.bank_rad(0.0))
    assert any("steering resumed" in text for t, text in gcs.texts if t >= start_s - 0.1)
    level = gcs.since(gcs.now_s - 1.0)
    assert abs(math.degrees(np.mean([s.roll_rad for s in level]))) < 1.5
    gcs.conn.close()


def test_adsb_reports_every_other_aircraft_where_it_is(sitl: FormationSitl) -> None:
    listener = _ground_station(sitl.ports[5], 6, keep=("ADSB_VEHICLE",))
    witness = _ground_station(sitl.ports[4], 5, keep=("GLOBAL_POSITION_INT",))
    assert witness.command_long(511, 33, 1e5) == 0  # GLOBAL_POSITION_INT at 10 Hz
    listener.fly(0.5)
    listener.messages.clear()
    start_s = listener.now_s
    deadline = time.monotonic() + 60
    while listener.now_s < start_s + 10.0 and time.monotonic() < deadline:
        listener.pump(0.005)
        while witness.pump(0.0) is not None:
            pass
    by_icao: dict[int, list[Any]] = {}
    for report in listener.messages:
        by_icao.setdefault(report.ICAO_address, []).append(report)
    assert sorted(by_icao) == [ICAO_ADDRESS_BASE + s for s in (1, 2, 3, 4, 5)]
    elapsed_s = listener.now_s - start_s
    for icao, seen in by_icao.items():
        # 1 Hz per target (the default: ArduPilot's), counted over simulated time
        assert len(seen) / elapsed_s == pytest.approx(1.0, rel=0.15), hex(icao)
        last = seen[-1]
        assert last.emitter_type == mavutil.mavlink.ADSB_EMITTER_TYPE_UAV
        assert last.altitude / 1000 == pytest.approx(START_ALTITUDE_M, abs=5.0)
        assert last.hor_velocity / 100 == pytest.approx(30.0, abs=5.0)
    # agent 4 (sysid 5, untouched, in CRUISE) is reported on the track its own telemetry
    # gives (GLOBAL_POSITION_INT at 10 Hz: points 3 m apart), whatever the delivery delays
    track = np.array([(m.lat, m.lon) for m in witness.messages], dtype=float) * 1e-7
    assert len(track) >= 20
    metres_per_deg = math.pi / 180 * 6_378_137.0
    scale = np.array([metres_per_deg, metres_per_deg * math.cos(math.radians(ORIGIN_DEG[0]))])
    for report in by_icao[ICAO_ADDRESS_BASE + 5][-10:]:
        point = np.array([report.lat, report.lon], dtype=float) * 1e-7
        miss_m = np.min(np.hypot(*((track - point) * scale).T))
        assert miss_m < 5.0
        assert report.heading / 100 == pytest.approx(START_HEADINGS_DEG[4], abs=2.0)
    listener.conn.close()
    witness.conn.close()


def test_mavproxy_reads_the_mode_refuses_disarm_in_flight_and_switches_modes(
    sitl: FormationSitl, tmp_path: Path
) -> None:
    script = mavproxy_script()
    if script is None:
        pytest.skip("MAVProxy is not installed (pip install --no-deps MAVProxy): test skipped")
    proc = start_mavproxy(sitl.ports[4], tmp_path)
    try:
        out = Lines(proc)
        out.wait_for("Detected vehicle 5:1", 30)
        out.wait_for("Mode CRUISE", 20)
        received = out.wait_for(" parameters", 30)  # the parameter download completed
        assert proc.stdin is not None
        proc.stdin.write("disarm\n")  # ArduPlane refuses to disarm in flight unless forced
        proc.stdin.flush()
        out.wait_for("COMPONENT_ARM_DISARM: FAILED", 20)
        proc.stdin.write("arm throttle\n")
        proc.stdin.flush()
        out.wait_for("COMPONENT_ARM_DISARM: ACCEPTED", 20)
        proc.stdin.write("mode GUIDED\n")
        proc.stdin.flush()
        out.wait_for("DO_SET_MODE: ACCEPTED", 20)
        out.wait_for("Mode GUIDED", 20)
        proc.stdin.write("mode LOITER\n")
        proc.stdin.flush()
        out.wait_for("Mode LOITER", 20)
        count = int(re.search(r"Received (\d+) parameters", received).group(1))
        assert count >= 9  # AIRSPEED_MIN/MAX/CRUISE, ROLL_LIMIT_DEG, SYSID_THISMAV, ADS-B, ...
    finally:
        if proc.stdin is not None:
            proc.stdin.close()
        stop_process(proc)


def test_mavsdk_discovers_the_jsbsim_aircraft_and_reads_its_telemetry(
    sitl: FormationSitl,
) -> None:
    if importlib.util.find_spec("mavsdk") is None:
        pytest.skip("mavsdk is not installed (pip install 'mavsdk>=4.1,<5'): test skipped")
    result = subprocess.run(
        [sys.executable, str(HERE / "mavsdk_client.py"), f"udpout://127.0.0.1:{sitl.ports[5]}"],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    values = dict(line.split("=", 1) for line in result.stdout.splitlines() if "=" in line)
    assert int(values["system_id"]) == 6
    assert float(values["latitude_deg"]) == pytest.approx(ORIGIN_DEG[0], abs=0.1)
    assert float(values["longitude_deg"]) == pytest.approx(ORIGIN_DEG[1], abs=0.1)
    assert float(values["absolute_altitude_m"]) == pytest.approx(START_ALTITUDE_M, abs=3.0)
    assert float(values["roll_deg"]) == pytest.approx(0.0, abs=2.0)  # CRUISE: wings level
    assert float(values["yaw_deg"]) % 360 == pytest.approx(START_HEADINGS_DEG[5], abs=2.0)
    assert values["in_air"] == "True" and values["armed"] == "True"


def test_sigterm_stops_it_cleanly_with_every_session_in_the_tlogs(sitl: FormationSitl) -> None:
    sitl.proc.send_signal(signal.SIGTERM)
    assert sitl.proc.wait(timeout=20) == 0
    names = sorted(p.name for p in sitl.tlog_dir.iterdir())
    assert names == [f"sysid{s}.tlog" for s in range(1, 7)]
    for system_id in (1, 2, 3, 4, 5, 6):
        records = list(read_tlog(sitl.tlog_dir / f"sysid{system_id}.tlog"))
        assert len(records) > 100, system_id
        stamps = [stamp for stamp, _ in records]
        assert stamps == sorted(stamps)


@pytest.mark.parametrize("speedup", ["0", "4"])
def test_duration_ends_the_run_by_itself(tmp_path: Path, speedup: str) -> None:
    command = _sitl_command("--base-port", "0", "--speedup", speedup, "--duration-s", "2")
    command += ["--runs-dir", str(tmp_path)]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=120, cwd=REPO, env=_env(), check=False
    )
    assert result.returncode == 0, result.stderr
    # ready once every port is bound, and why it stopped at the end
    assert result.stdout.splitlines()[-2:] == ["ready", "stopped duration"]
    # the default tlog directory: runs/<mission>-sitl-<time>/
    (run,) = tmp_path.iterdir()
    assert run.name.startswith("j3cub-triangle-sitl-")
    assert len(list(run.glob("sysid*.tlog"))) == 6


def test_a_kinematic_mission_is_refused_naming_the_aircraft_section(tmp_path: Path) -> None:
    command = _sitl_command("--base-port", "0")
    command[4] = str(REPO / "missions" / "triangle.yaml")
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=120, cwd=REPO, env=_env(), check=False
    )
    assert result.returncode == 2
    assert "aircraft" in result.stderr and "triangle.yaml" in result.stderr
    assert result.stdout == ""


def test_mission_links_section_sets_signing_and_adsb_rate_and_flags_override(
    tmp_path: Path,
) -> None:
    import hashlib

    import yaml

    data = yaml.safe_load(MISSION.read_text())
    data["links"] = {"signing_key_file": "fleet.key", "adsb_rate_hz": 1, "base_port": 15500}
    (tmp_path / "fleet.key").write_text("formation secret\n")
    mission = tmp_path / "signed.yaml"
    mission.write_text(yaml.safe_dump(data))
    command = _sitl_command("--base-port", "0", "--speedup", "8", "--tlog-dir", str(tmp_path))
    command[4] = str(mission)
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=REPO, env=_env()
    )
    try:
        out = Lines(proc, name="formation sitl")
        out.wait_for("ready", 90)
        # --base-port 0 overrode links.base_port
        ports = [int(m.group(3)) for m in map(ANNOUNCEMENT.match, out.seen) if m is not None]
        assert len(ports) == 6 and 15500 not in ports
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{ports[0]}", source_system=255, dialect="ardupilotmega"
        )
        gcs = GroundStation(conn, 1, keep=("COMMAND_ACK", "ADSB_VEHICLE", "HEARTBEAT"))
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT", "HEARTBEAT")
        gcs.messages.clear()
        conn.mav.command_long_send(1, 1, 176, 0, 1, PlaneMode.GUIDED, 0, 0, 0, 0, 0)
        # telemetry flows to an unsigned client for 4 heartbeats (4 s simulated)...
        gcs.wait(
            lambda m: sum(x.get_type() == "HEARTBEAT" for x in gcs.messages) >= 5,
            "5 heartbeats",
        )
        kinds = [m.get_type() for m in gcs.messages]
        first, last = kinds.index("HEARTBEAT"), len(kinds) - 1
        assert "COMMAND_ACK" not in kinds  # ...its unsigned command is dropped...
        # ...and ADS-B comes at the file's 1 Hz per target (5 targets over 4 s)
        assert kinds[first:last].count("ADSB_VEHICLE") == pytest.approx(20, abs=5)
        conn.setup_signing(hashlib.sha256(b"formation secret").digest(), sign_outgoing=True)
        assert gcs.command_long(176, 1, PlaneMode.GUIDED) == 0  # signed: accepted
        gcs.conn.close()
    finally:
        stop_process(proc)

"""The SITL runner's life cycle, signing over UDP, and the fdm fleet adapter."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from sitl_thread import SitlThread

from mavlink_bridge.autopilot.fleet_vehicle import FdmFleetVehicle
from mavlink_bridge.autopilot.sitl import SitlConfig, SitlRunner, run_sitl
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.autopilot.vehicle import AutopilotCommand
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import read_tlog

WORKTREE = Path(__file__).resolve().parents[2]


@pytest.mark.network
@pytest.mark.parametrize("offload", [False, True])
def test_run_sitl_paces_to_the_speedup_and_stops_on_the_event(
    tmp_path: Path, offload: bool
) -> None:
    started: list[list[str]] = []

    async def scenario() -> tuple[float, float]:
        stop = asyncio.Event()
        fleet = line_abreast(2)
        task = asyncio.create_task(
            run_sitl(
                fleet,
                SitlConfig(base_port=0, speedup=5.0, tlog_dir=tmp_path, offload_fleet_step=offload),
                stop_event=stop,
                on_started=started.append,
            )
        )
        t0 = time.monotonic()
        while fleet.time_s < 5.0:
            await asyncio.sleep(0.01)
        wall = time.monotonic() - t0
        stop.set()
        stats = await asyncio.wait_for(task, 5.0)
        return wall, stats.sim_time_s

    wall_s, sim_s = asyncio.run(scenario())
    # 5 s simulated at 5x: never faster than paced. No upper bound: how much slower it runs
    # depends only on the machine's load, and a test must not (it failed at 3.1 s under load).
    assert wall_s >= 0.95
    assert sim_s >= 5.0
    assert len(started) == 1 and len(started[0]) == 2
    assert all(s.startswith("udpout:127.0.0.1:") for s in started[0])
    # no client ever sent: nothing was sent, and the (empty) logs exist
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sysid1.tlog", "sysid2.tlog"]


@pytest.mark.network
def test_ports_follow_base_port_and_sysid() -> None:
    async def scenario() -> list[int]:
        for attempt in range(20):
            base = 20000 + 37 * attempt + os.getpid() % 1000 * 10
            runner = SitlRunner(line_abreast(3), SitlConfig(base_port=base))
            try:
                await runner.start()
            except OSError:
                continue  # taken: probe another base
            ports = runner.ports
            runner.close()
            return [p - base for p in ports]
        raise AssertionError("no free base port found")

    assert asyncio.run(scenario()) == [0, 1, 2]


@pytest.mark.network
def test_signing_over_udp_rejects_unsigned_commands_while_telemetry_flows(tmp_path: Path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text("formation secret\n")
    config = SitlConfig(base_port=0, speedup=5.0, signing_key_file=key_file)
    with SitlThread(line_abreast(1), config) as sitl:
        plain = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{sitl.ports[0]}", source_system=254, dialect="ardupilotmega"
        )
        plain.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert plain.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
        plain.mav.command_long_send(1, 1, 176, 0, 1, PlaneMode.GUIDED, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:  # telemetry keeps coming, no ACK does
            msg = plain.recv_match(blocking=True, timeout=0.2)
            assert msg is None or msg.get_type() != "COMMAND_ACK"
        endpoint = sitl.runner.endpoints[0]
        assert endpoint.mode == PlaneMode.CRUISE
        assert endpoint.counters.bad_signatures >= 1
        plain.close()
        signed = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{sitl.ports[0]}", source_system=253, dialect="ardupilotmega"
        )
        import hashlib

        signed.setup_signing(hashlib.sha256(b"formation secret").digest(), sign_outgoing=True)
        signed.mav.command_long_send(1, 1, 176, 0, 1, PlaneMode.GUIDED, 0, 0, 0, 0, 0)
        ack = signed.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == 0
        assert endpoint.mode == PlaneMode.GUIDED
        signed.close()


@pytest.mark.network
def test_python_m_mavlink_bridge_serves_until_sigint_and_flushes_logs(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(WORKTREE))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mavlink_bridge",
            "--aircraft",
            "2",
            "--base-port",
            "0",
            "--speedup",
            "4",
            "--tlog-dir",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.startswith("sysid 1: udpout:127.0.0.1:"), first
        port = int(first.rsplit(":", 1)[1])
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
        conn.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    records = list(read_tlog(tmp_path / "sysid1.tlog"))
    assert any(packet[7] == 0 and packet[5] == 255 for _, packet in records)  # our heartbeat


@dataclass(frozen=True)
class _FdmCommand:
    """Shape of fdm's AutopilotCommand (the agreed interface)."""

    airspeed_m_s: float
    altitude_msl_m: float
    turn_rate_ned_rad_s: float | None
    bank_rad: float | None


class _FakeFdmFleet:
    """Records what the adapter passes on; state and stepping come from the stand-in."""

    def __init__(self) -> None:
        self._inner = line_abreast(2)
        self.envelope = self._inner.envelope
        self.commands: list[tuple[int, _FdmCommand]] = []

    @property
    def time_s(self) -> float:
        return self._inner.time_s

    def step(self, dt_s: float) -> None:
        self._inner.step(dt_s)

    def state(self) -> object:
        return self._inner.state()

    def set_command(self, index: int, command: _FdmCommand) -> None:
        self.commands.append((index, command))


def test_fdm_adapter_passes_commands_on_in_fdms_type() -> None:
    fake = _FakeFdmFleet()
    vehicle = FdmFleetVehicle(fake, command_type=_FdmCommand)
    vehicle.set_command(1, AutopilotCommand(22.0, 710.0, bank_rad=math.radians(10)))
    assert fake.commands == [(1, _FdmCommand(22.0, 710.0, None, math.radians(10)))]
    vehicle.step(0.5)
    assert vehicle.time_s == pytest.approx(0.5)
    np.testing.assert_array_equal(vehicle.state().altitude_msl_m, [700.0, 700.0])
    assert vehicle.envelope.v_max_m_s == 30.0
    with pytest.raises(ValueError, match="no 'step'"):
        FdmFleetVehicle(object(), command_type=_FdmCommand)

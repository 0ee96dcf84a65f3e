"""The fdm adapter against the REAL JSBSim fleet of missions/j3cub-triangle.yaml (no sockets
except where marked)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fdm
from closed_loop.mission_fleet import build_fleet
from guidance.mission import load_mission
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint, EndpointConfig
from mavlink_bridge.autopilot.fleet_vehicle import FdmFleetVehicle
from mavlink_bridge.autopilot.vehicle import AutopilotCommand, aircraft_states
from mavlink_bridge.wire.modes import PlaneMode

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"


@pytest.fixture(scope="module")
def vehicle() -> FdmFleetVehicle:
    return FdmFleetVehicle(build_fleet(load_mission(MISSION)))


def test_real_fleet_state_splits_into_aircraft_at_the_mission_start(
    vehicle: FdmFleetVehicle,
) -> None:
    states = aircraft_states(vehicle.state())
    assert len(states) == 6
    headings = [74.4, 37.9, 61.1, 86.4, 106.7, 134.2]
    for state, heading_deg in zip(states, headings, strict=True):
        assert state.airspeed_m_s == pytest.approx(30.0, abs=0.05)
        assert state.altitude_msl_m == pytest.approx(400.0, abs=0.05)
        assert math.degrees(state.yaw_rad) == pytest.approx(heading_deg, abs=0.05)
        assert state.roll_rad == pytest.approx(0.0, abs=0.01)


def test_envelope_becomes_the_airspeed_and_roll_limit_parameters(
    vehicle: FdmFleetVehicle,
) -> None:
    envelope = vehicle.envelope
    state = aircraft_states(vehicle.state())[0]
    endpoint = AutopilotEndpoint(
        EndpointConfig(
            system_id=1,
            v_min_m_s=envelope.v_min_m_s,
            v_max_m_s=envelope.v_max_m_s,
            omega_max_rad_s=envelope.omega_max_rad_s,
            bank_limit_rad=envelope.bank_limit_rad,
        ),
        state,
        vehicle.time_s,
    )
    # fdm/envelopes/J3Cub.yaml: 24..38 m/s, 35 deg; cruise = the mission's speed c
    assert endpoint.params["AIRSPEED_MIN"] == 24.0
    assert endpoint.params["AIRSPEED_MAX"] == 38.0
    assert endpoint.params["ROLL_LIMIT_DEG"] == pytest.approx(35.0)
    assert endpoint.params["AIRSPEED_CRUISE"] == pytest.approx(30.0, abs=0.05)
    assert endpoint.mode == PlaneMode.CRUISE and endpoint.armed


def test_commands_reach_fdm_as_its_own_type(vehicle: FdmFleetVehicle) -> None:
    vehicle.set_command(2, AutopilotCommand(33.0, 410.0, bank_rad=0.2))
    vehicle.set_command(3, AutopilotCommand(28.0, 395.0, turn_rate_ned_rad_s=-0.05))
    inner = vehicle._fleet
    assert inner.commands[2] == fdm.AutopilotCommand(33.0, 410.0, bank_rad=0.2)
    assert inner.commands[3] == fdm.AutopilotCommand(28.0, 395.0, turn_rate_ned_rad_s=-0.05)
    t0 = vehicle.time_s
    vehicle.step(0.5)
    assert vehicle.time_s == pytest.approx(t0 + 0.5)
    state = vehicle.state()
    assert np.isnan(state.command_turn_rate_rad_s[2]) and state.command_bank_rad[2] == 0.2


@pytest.mark.network
def test_fleet_stepped_in_a_worker_thread_ends_cleanly() -> None:
    # Bug covered: offloaded through asyncio's default executor, stepping the JSBSim fleet
    # aborted the interpreter at loop shutdown (jsbsim 1.3.3, fdm's per-thread logging
    # bridge; "PyThreadState_Get: the function must be called with the GIL held"). The
    # runner now owns its one worker thread. In a child process, since the failure is an
    # abort; 10 s simulated, as 1 s did not reproduce it.
    script = (
        "import math\n"
        "from closed_loop.mission_fleet import build_fleet\n"
        "from guidance.mission import load_mission\n"
        "from mavlink_bridge.autopilot.fleet_vehicle import FdmFleetVehicle\n"
        "from mavlink_bridge.autopilot.sitl import SitlConfig, SitlRunner\n"
        "import asyncio\n"
        f"fleet = FdmFleetVehicle(build_fleet(load_mission({str(MISSION)!r})))\n"
        "async def main():\n"
        "    runner = SitlRunner(fleet, SitlConfig(base_port=0, speedup=math.inf,\n"
        "                                          offload_fleet_step=True))\n"
        "    await runner.start()\n"
        "    stats = await runner.run(duration_s=10.0)\n"
        "    runner.close()\n"
        "    print(round(stats.sim_time_s, 3))\n"
        "asyncio.run(main())\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert float(result.stdout.split()[-1]) == pytest.approx(10.0, abs=0.02)

"""The vehicle interface and the kinematic stand-in fleet (analytic answers)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from guidance.frames import STANDARD_GRAVITY_M_S2 as GRAVITY_M_S2
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.autopilot.vehicle import AutopilotCommand, aircraft_states


def test_command_needs_exactly_one_lateral_target_and_finite_values() -> None:
    with pytest.raises(ValueError, match="exactly one"):
        AutopilotCommand(20.0, 700.0)
    with pytest.raises(ValueError, match="exactly one"):
        AutopilotCommand(20.0, 700.0, turn_rate_ned_rad_s=0.1, bank_rad=0.1)
    with pytest.raises(ValueError, match="must be finite"):
        AutopilotCommand(math.nan, 700.0, bank_rad=0.0)


def test_stand_in_coordinated_turn_matches_g_tan_bank_over_v() -> None:
    fleet = line_abreast(2)
    bank = math.radians(20.0)
    fleet.set_command(0, AutopilotCommand(20.0, 700.0, bank_rad=bank))
    fleet.set_command(1, AutopilotCommand(20.0, 700.0, turn_rate_ned_rad_s=0.2))
    for _ in range(500):
        fleet.step(0.02)
    rates = fleet.turn_rate_ned_rad_s
    assert rates[0] == pytest.approx(GRAVITY_M_S2 * math.tan(bank) / 20.0, rel=1e-6)
    assert rates[1] == pytest.approx(0.2, rel=1e-6)
    state = fleet.state()
    # a turn-rate command banks to atan(V omega / g)
    assert state.attitude_rad[1, 0] == pytest.approx(math.atan(20.0 * 0.2 / GRAVITY_M_S2), rel=1e-6)
    assert state.groundspeed_m_s[0] == pytest.approx(20.0)


def test_aircraft_states_checks_shapes() -> None:
    state = line_abreast(3).state()
    assert len(aircraft_states(state)) == 3
    bad = replace(state, velocity_ned_m_s=np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"velocity_ned_m_s: expected shape \(3, 3\)"):
        aircraft_states(bad)

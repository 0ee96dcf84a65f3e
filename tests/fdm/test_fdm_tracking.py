"""Tracking quality of the autopilot on the JSBSim J3Cub (issue 3's numbers).

Short simulated flights of one aircraft, stepped like a guidance loop would
(1/30 s steps, state read after each).  The limits are the issue's:

- turn-rate step 0 -> 0.15 rad/s: within 10 % in <= 6 s, overshoot <= 15 %;
- airspeed step of 5 m/s: within 0.5 m/s in <= 12 s;
- altitude within 2 m of its command through both, and within 0.5 m in calm
  straight flight; in a steady 5 m/s wind the same for airspeed and altitude;
- bank-command form (MAVLink SET_ATTITUDE_TARGET roll): tracks 20 degrees.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pytest

from fdm.aircraft import Pose
from fdm.autopilot import AutopilotCommand
from fdm.config import CALM, WindConfig
from fdm.fleet import Fleet
from fdm.response import overshoot_fraction, settling_time_s

ALTITUDE_M = 400.0
STEP_TIME_S = 2.0
WIND_5 = WindConfig(wind_north_m_s=-4.0, wind_east_m_s=3.0)  # 5 m/s towards the south-east
G = 9.80665


@dataclass(frozen=True)
class Record:
    """Time histories of one flight, each of shape (T,)."""

    time_s: npt.NDArray[np.float64]
    heading_rate_rad_s: npt.NDArray[np.float64]
    airspeed_m_s: npt.NDArray[np.float64]
    groundspeed_m_s: npt.NDArray[np.float64]
    altitude_msl_m: npt.NDArray[np.float64]
    roll_rad: npt.NDArray[np.float64]

    @property
    def max_altitude_error_m(self) -> float:
        return float(np.max(np.abs(self.altitude_msl_m - ALTITUDE_M)))


def fly(
    airspeed_m_s: float,
    schedule: Callable[[float], AutopilotCommand],
    duration_s: float,
    wind: WindConfig = CALM,
    heading_rad: float = math.radians(40.0),
) -> Record:
    pose = Pose(math.radians(30.0), math.radians(-97.0), ALTITUDE_M, heading_rad)
    fleet = Fleet.from_poses("J3Cub", [pose], airspeed_m_s, wind=wind)
    rows = []
    while fleet.time_s < duration_s - 1e-9:
        fleet.set_command(0, schedule(fleet.time_s))
        fleet.step(1.0 / 30.0)
        s = fleet.state()
        rows.append(
            (
                s.time_s,
                s.heading_rate_rad_s[0],
                s.airspeed_m_s[0],
                s.groundspeed_m_s[0],
                s.altitude_msl_m[0],
                s.attitude_rad[0, 0],
            )
        )
    columns = np.asarray(rows).T
    return Record(*columns)


def turn_rate_step(airspeed_m_s: float) -> Callable[[float], AutopilotCommand]:
    def schedule(t: float) -> AutopilotCommand:
        omega = 0.15 if t >= STEP_TIME_S else 0.0
        return AutopilotCommand(airspeed_m_s, ALTITUDE_M, turn_rate_ned_rad_s=omega)

    return schedule


def airspeed_step(v0: float, v1: float) -> Callable[[float], AutopilotCommand]:
    def schedule(t: float) -> AutopilotCommand:
        return AutopilotCommand(v1 if t >= STEP_TIME_S else v0, ALTITUDE_M, turn_rate_ned_rad_s=0.0)

    return schedule


@pytest.mark.parametrize("wind", [CALM, WIND_5], ids=["calm", "wind5"])
@pytest.mark.parametrize("airspeed_m_s", [25.0, 30.0, 35.0])
def test_turn_rate_step(airspeed_m_s: float, wind: WindConfig) -> None:
    r = fly(airspeed_m_s, turn_rate_step(airspeed_m_s), 14.0, wind)
    settle = settling_time_s(r.time_s, r.heading_rate_rad_s, 0.15, 0.015, STEP_TIME_S)
    overshoot = overshoot_fraction(r.time_s, r.heading_rate_rad_s, 0.0, 0.15, STEP_TIME_S)
    assert settle <= 6.0, f"turn rate settled in {settle:.2f} s"
    assert overshoot <= 0.15, f"turn-rate overshoot {overshoot:.1%}"
    assert r.max_altitude_error_m <= 2.0
    # the final bank is the coordinated-turn bank atan(omega V / g), within 2 degrees
    assert abs(r.roll_rad[-1] - math.atan(0.15 * airspeed_m_s / G)) < math.radians(2.0)


@pytest.mark.parametrize("wind", [CALM, WIND_5], ids=["calm", "wind5"])
@pytest.mark.parametrize(("v0", "v1"), [(25.0, 30.0), (30.0, 35.0), (35.0, 30.0), (30.0, 25.0)])
def test_airspeed_step(v0: float, v1: float, wind: WindConfig) -> None:
    r = fly(v0, airspeed_step(v0, v1), 22.0, wind)
    settle = settling_time_s(r.time_s, r.airspeed_m_s, v1, 0.5, STEP_TIME_S)
    assert settle <= 12.0, f"airspeed settled in {settle:.2f} s"
    assert r.max_altitude_error_m <= 2.0


@pytest.mark.parametrize("wind", [CALM, WIND_5], ids=["calm", "wind5"])
@pytest.mark.parametrize("airspeed_m_s", [25.0, 30.0, 35.0])
def test_straight_flight_holds_altitude(airspeed_m_s: float, wind: WindConfig) -> None:
    def hold(t: float) -> AutopilotCommand:
        return AutopilotCommand(airspeed_m_s, ALTITUDE_M, turn_rate_ned_rad_s=0.0)

    # heading 143 degrees: straight downwind in WIND_5
    r = fly(airspeed_m_s, hold, 20.0, wind, heading_rad=math.atan2(3.0, -4.0))
    assert r.max_altitude_error_m <= 0.5
    assert np.max(np.abs(r.airspeed_m_s - airspeed_m_s)) <= 0.5
    if wind is WIND_5:
        # the wind is really there: a 5 m/s tail wind
        assert np.allclose(r.groundspeed_m_s - r.airspeed_m_s, 5.0, atol=0.3)


def test_bank_command_tracks_20_degrees() -> None:
    bank = math.radians(20.0)

    def schedule(t: float) -> AutopilotCommand:
        return AutopilotCommand(30.0, ALTITUDE_M, bank_rad=bank if t >= STEP_TIME_S else 0.0)

    r = fly(30.0, schedule, 12.0)
    settle = settling_time_s(r.time_s, r.roll_rad, bank, math.radians(1.0), STEP_TIME_S)
    assert settle <= 4.0, f"bank settled in {settle:.2f} s"
    assert np.max(r.roll_rad) <= bank + math.radians(2.0)
    assert r.max_altitude_error_m <= 2.0
    # and a 20 degree bank turns at g tan(20 deg) / V
    assert math.isclose(r.heading_rate_rad_s[-1], G * math.tan(bank) / 30.0, rel_tol=0.05)


def test_altitude_step_is_flown_without_overshoot() -> None:
    # The issue sets no number for altitude steps; this guards the climb
    # against regressions (the climb-rate loop's time constant is ~3 s).
    def schedule(t: float) -> AutopilotCommand:
        target = ALTITUDE_M + (10.0 if t >= STEP_TIME_S else 0.0)
        return AutopilotCommand(30.0, target, turn_rate_ned_rad_s=0.0)

    r = fly(30.0, schedule, 20.0)
    settle = settling_time_s(r.time_s, r.altitude_msl_m, ALTITUDE_M + 10.0, 0.5, STEP_TIME_S)
    assert settle <= 15.0
    assert np.max(r.altitude_msl_m) <= ALTITUDE_M + 10.0 + 1.0


def test_moderate_turbulence_stays_near_altitude_and_speed() -> None:
    turbulence = WindConfig(
        wind_north_m_s=5.0, turbulence_severity=3, turbulence_windspeed_20ft_m_s=7.7
    )

    def schedule(t: float) -> AutopilotCommand:
        return AutopilotCommand(30.0, ALTITUDE_M, turn_rate_ned_rad_s=0.1 if t >= 5.0 else 0.0)

    r = fly(30.0, schedule, 30.0, turbulence)
    assert r.max_altitude_error_m <= 4.0
    assert np.max(np.abs(r.airspeed_m_s - 30.0)) <= 4.0
    # turbulence is on: the airspeed is visibly disturbed
    assert np.std(r.airspeed_m_s) > 0.2


@pytest.mark.parametrize("climb_m", [60.0, -60.0])
def test_large_altitude_change_at_low_speed_keeps_airspeed(climb_m: float) -> None:
    # Regression: without energy protection a 60 m climb at 24 m/s bled the
    # J3Cub down to 16.5 m/s (below its trim range) on full throttle.
    def schedule(t: float) -> AutopilotCommand:
        target = ALTITUDE_M + (climb_m if t >= STEP_TIME_S else 0.0)
        return AutopilotCommand(24.0, target, turn_rate_ned_rad_s=0.0)

    r = fly(24.0, schedule, 45.0)
    assert 22.0 <= float(np.min(r.airspeed_m_s)) and float(np.max(r.airspeed_m_s)) <= 26.5
    settle = settling_time_s(r.time_s, r.altitude_msl_m, ALTITUDE_M + climb_m, 1.0, STEP_TIME_S)
    assert settle <= 40.0

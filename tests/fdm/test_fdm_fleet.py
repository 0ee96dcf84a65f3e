"""The fleet interface the SITL simulator drives."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import fdm.fleet as fleet_module
from fdm.aircraft import Aircraft, Pose, TrimPoint
from fdm.autopilot import AutopilotCommand
from fdm.config import WindConfig
from fdm.envelope import Envelope
from fdm.errors import ModelNotFoundError, TrimError
from fdm.fleet import Fleet, FleetState

LAT0, LON0 = math.radians(30.0), math.radians(-97.0)
METRE_LON_RAD = 1.0 / (6_378_137.0 * math.cos(LAT0))


def poses(n: int) -> list[Pose]:
    return [
        Pose(LAT0, LON0 + 150.0 * i * METRE_LON_RAD, 400.0 + 10.0 * i, 0.5 * i) for i in range(n)
    ]


@pytest.fixture(scope="module")
def fleet3_state() -> tuple[Fleet, FleetState]:
    fleet = Fleet.from_poses("J3Cub", poses(3), [26.0, 30.0, 34.0])
    fleet.set_command(1, AutopilotCommand(30.0, 410.0, turn_rate_ned_rad_s=0.1))
    fleet.set_command(2, AutopilotCommand(34.0, 420.0, bank_rad=math.radians(-15.0)))
    fleet.step(8.0)
    return fleet, fleet.state()


def test_state_shapes_agent_axis_first(fleet3_state: tuple[Fleet, FleetState]) -> None:
    _, s = fleet3_state
    assert s.n == 3
    for name in (
        "latitude_rad",
        "longitude_rad",
        "altitude_msl_m",
        "airspeed_m_s",
        "groundspeed_m_s",
        "heading_rate_rad_s",
        "course_rate_rad_s",
        "throttle",
        "command_airspeed_m_s",
        "command_turn_rate_rad_s",
        "command_bank_rad",
    ):
        assert getattr(s, name).shape == (3,), name
    for name in ("velocity_ned_m_s", "attitude_rad", "body_rates_rad_s", "wind_ned_m_s"):
        assert getattr(s, name).shape == (3, 3), name
    assert math.isclose(s.time_s, 8.0, abs_tol=1e-9)
    assert np.all((s.attitude_rad[:, 2] >= 0.0) & (s.attitude_rad[:, 2] < 2 * math.pi))


def test_each_aircraft_flies_its_own_command(fleet3_state: tuple[Fleet, FleetState]) -> None:
    _, s = fleet3_state
    # 0: straight, 1: turning right at 0.1 rad/s, 2: banked 15 degrees left
    assert abs(s.heading_rate_rad_s[0]) < 0.005
    assert math.isclose(s.heading_rate_rad_s[1], 0.1, abs_tol=0.01)
    assert math.isclose(s.attitude_rad[2, 0], math.radians(-15.0), abs_tol=math.radians(1.0))
    assert s.heading_rate_rad_s[2] < -0.05
    assert np.allclose(s.airspeed_m_s, [26.0, 30.0, 34.0], atol=0.5)
    # commands in force: NaN marks the form not used
    assert np.isnan(s.command_bank_rad[:2]).all() and not np.isnan(s.command_bank_rad[2])
    assert np.isnan(s.command_turn_rate_rad_s[2]) and s.command_turn_rate_rad_s[1] == 0.1
    assert s.command_altitude_msl_m.tolist() == [400.0, 410.0, 420.0]
    # in calm air the ground-track rate is the heading rate
    assert np.allclose(s.course_rate_rad_s, s.heading_rate_rad_s, atol=1e-3)
    assert np.allclose(s.turn_rate_ned_rad_s, s.heading_rate_rad_s)


def test_fractional_steps_accumulate(fleet3_state: tuple[Fleet, FleetState]) -> None:
    fleet = Fleet.from_poses("J3Cub", poses(1), 30.0)
    for _ in range(100):
        fleet.step(0.01)  # 1.2 JSBSim steps each: the remainder is carried
    assert math.isclose(fleet.time_s, 1.0, abs_tol=1e-9)
    fleet.step(0.0)
    assert math.isclose(fleet.time_s, 1.0, abs_tol=1e-9)
    fleet.step(0.004)  # under half a step: no step yet
    assert math.isclose(fleet.time_s, 1.0, abs_tol=1e-9)
    fleet.step(0.0044)  # now past one step
    assert math.isclose(fleet.time_s, 1.0 + 1.0 / 120.0, abs_tol=1e-9)
    with pytest.raises(ValueError):
        fleet.step(-0.1)
    with pytest.raises(ValueError):
        fleet.step(math.nan)


def test_envelope_and_bad_inputs() -> None:
    fleet = Fleet.from_poses("J3Cub", poses(2), 30.0)
    assert isinstance(fleet.envelope, Envelope) and fleet.envelope.v_max_m_s == 38.0
    assert len(fleet) == fleet.n == 2
    with pytest.raises(IndexError):
        fleet.set_command(2, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=0.0))
    with pytest.raises(ValueError):
        fleet.set_command(0, AutopilotCommand(30.0, math.nan, turn_rate_ned_rad_s=0.0))
    with pytest.raises(ModelNotFoundError, match="NoSuchPlane"):
        Fleet.from_poses("NoSuchPlane", poses(1), 30.0)
    with pytest.raises(ValueError, match="divide"):
        Fleet.from_poses("J3Cub", poses(1), 30.0, autopilot_rate_hz=50.0)
    with pytest.raises(ValueError, match="airspeeds"):
        Fleet.from_poses("J3Cub", poses(2), [30.0])


def test_turbulence_is_independent_per_aircraft() -> None:
    wind = WindConfig(turbulence_severity=3, turbulence_windspeed_20ft_m_s=7.7)
    fleet = Fleet.from_poses("J3Cub", poses(2), 30.0, wind=wind, rng=np.random.default_rng(7))
    samples = []
    for _ in range(30):
        fleet.step(0.1)
        samples.append(fleet.state().wind_ned_m_s[:, 0])
    north = np.asarray(samples)
    assert np.std(north[:, 0]) > 0.05
    assert np.max(np.abs(north[:, 0] - north[:, 1])) > 0.1


def test_course_rate_differs_from_heading_rate_in_wind() -> None:
    wind = WindConfig(wind_north_m_s=8.0)
    fleet = Fleet.from_poses("J3Cub", [Pose(LAT0, LON0, 400.0, math.pi / 2)], 25.0, wind=wind)
    fleet.set_command(0, AutopilotCommand(25.0, 400.0, turn_rate_ned_rad_s=0.12))
    fleet.step(6.0)
    s = fleet.state()
    # heading rate is the commanded one; the ground track turns at a different rate
    assert math.isclose(s.heading_rate_rad_s[0], 0.12, abs_tol=0.01)
    assert abs(s.course_rate_rad_s[0] - s.heading_rate_rad_s[0]) > 0.01
    # and the ground velocity is the air velocity plus the wind
    yaw = s.attitude_rad[0, 2]
    course = s.course_rad[0]
    assert math.isclose(
        math.atan2(s.velocity_ned_m_s[0, 1], s.velocity_ned_m_s[0, 0]) % (2 * math.pi), course
    )
    assert abs(yaw - course) > 0.05


def test_course_rate_matches_finite_difference_of_course() -> None:
    wind = WindConfig(wind_north_m_s=8.0)
    fleet = Fleet.from_poses("J3Cub", [Pose(LAT0, LON0, 400.0, math.pi / 2)], 25.0, wind=wind)
    fleet.set_command(0, AutopilotCommand(25.0, 400.0, turn_rate_ned_rad_s=0.12))
    fleet.step(4.0)
    for _ in range(6):
        s0 = fleet.state()
        fleet.step(0.5)
        s1 = fleet.state()
        dcourse = (s1.course_rad[0] - s0.course_rad[0] + math.pi) % (2 * math.pi) - math.pi
        mean_rate = 0.5 * (s0.course_rate_rad_s[0] + s1.course_rate_rad_s[0])
        assert math.isclose(dcourse / 0.5, mean_rate, rel_tol=0.03)


def test_ten_aircraft_under_random_commands_stay_in_envelope() -> None:
    # a guidance-like stream: new in-envelope commands every 2 s for 60 s, in
    # steady wind and light turbulence; nothing diverges, limits hold
    rng = np.random.default_rng(3)
    wind = WindConfig(wind_east_m_s=4.0, turbulence_severity=1, turbulence_windspeed_20ft_m_s=5.0)
    fleet = Fleet.from_poses("J3Cub", poses(10), 30.0, wind=wind, rng=rng)
    env = fleet.envelope
    worst_altitude_m = 0.0
    worst_bank_rad = 0.0
    airspeeds = []
    for k in range(600):
        if k % 20 == 0:
            for i in range(fleet.n):
                fleet.set_command(
                    i,
                    AutopilotCommand(
                        float(rng.uniform(env.v_min_m_s, env.v_max_m_s)),
                        400.0 + 10.0 * i,
                        turn_rate_ned_rad_s=float(rng.uniform(-0.15, 0.15)),
                    ),
                )
        fleet.step(0.1)
        s = fleet.state()
        worst_altitude_m = max(
            worst_altitude_m, float(np.max(np.abs(s.altitude_msl_m - s.command_altitude_msl_m)))
        )
        worst_bank_rad = max(worst_bank_rad, float(np.max(np.abs(s.attitude_rad[:, 0]))))
        airspeeds.append(s.airspeed_m_s)
    assert worst_altitude_m < 5.0
    assert worst_bank_rad < env.bank_limit_rad + math.radians(3.0)
    v = np.asarray(airspeeds)
    assert v.min() > env.v_min_m_s - 1.5 and v.max() < env.v_max_m_s + 1.5


def test_wind_per_aircraft() -> None:
    winds = [WindConfig(), WindConfig(wind_east_m_s=6.0)]
    fleet = Fleet.from_poses("J3Cub", poses(2), 30.0, wind=winds)
    fleet.step(1.0)
    s = fleet.state()
    assert np.allclose(s.wind_ned_m_s, [[0.0, 0.0, 0.0], [0.0, 6.0, 0.0]], atol=1e-9)
    with pytest.raises(ValueError, match="WindConfig"):
        Fleet.from_poses("J3Cub", poses(2), 30.0, wind=winds[:1])


class _UntrimmableAircraft(Aircraft):
    """A J3Cub whose JSBSim trim always fails, to exercise the flown fallback."""

    def initialise(self, pose: Pose, airspeed_m_s: float, **kwargs: Any) -> TrimPoint:
        if kwargs.get("trim", True):
            raise TrimError(self.model, airspeed_m_s, pose.altitude_msl_m, "forced by the test")
        return super().initialise(pose, airspeed_m_s, **kwargs)


def test_auto_trim_falls_back_to_flown_and_jsbsim_trim_raises(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(fleet_module, "Aircraft", _UntrimmableAircraft)
    with pytest.raises(TrimError, match="forced by the test"):
        Fleet.from_poses("J3Cub", poses(1), 28.0, trim="jsbsim")
    fleet = Fleet.from_poses("J3Cub", poses(1), 28.0, trim="auto")
    assert fleet.trim is fleet_module.flown_trim_table(
        "J3Cub",
        400.0,
        fleet.trim.airspeed_m_s.tolist(),
        fleet.envelope,
        (),
        fleet.autopilot.gains,
    )
    fleet.step(10.0)
    s = fleet.state()
    assert abs(s.altitude_msl_m[0] - 400.0) < 1.0 and abs(s.airspeed_m_s[0] - 28.0) < 0.5

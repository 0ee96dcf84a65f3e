"""The JSBSim wrapper: loading, trim, frames and units, wind, silence."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from fdm.aircraft import DEFAULT_AIRCRAFT_DIR, Aircraft, Pose, trim_table
from fdm.config import WindConfig
from fdm.envelope import load_envelope
from fdm.errors import ModelNotFoundError, TrimError
from fdm.fleet import Fleet
from fdm.trim import flown_trim_table


def test_unknown_model_error_names_it() -> None:
    with pytest.raises(ModelNotFoundError, match="NoSuchPlane"):
        Aircraft("NoSuchPlane")


def test_unknown_model_is_a_file_not_found_error() -> None:
    with pytest.raises(FileNotFoundError):
        Aircraft("../J3Cub")


def test_custom_model_folder(tmp_path: Path, start_pose: Pose) -> None:
    # a project folder of custom models: here a renamed copy of the J3Cub
    folder = tmp_path / "MyCub"
    shutil.copytree(DEFAULT_AIRCRAFT_DIR / "J3Cub", folder)
    (folder / "J3Cub.xml").rename(folder / "MyCub.xml")
    plane = Aircraft("MyCub", aircraft_dirs=(tmp_path,))
    point = plane.initialise(start_pose, 30.0)
    assert 0.0 < point.throttle < 1.0


def test_trim_gives_level_flight(start_pose: Pose) -> None:
    plane = Aircraft()
    point = plane.initialise(start_pose, 30.0)
    assert -1.0 < point.elevator < 1.0 and 0.2 < point.throttle < 0.9
    plane.run(5 * 120)  # 5 s on the trimmed, fixed controls
    state = plane.state()
    assert math.isclose(state.time_s, 5.0, abs_tol=1e-9)
    assert abs(state.altitude_msl_m - 400.0) < 0.5
    assert abs(state.airspeed_m_s - 30.0) < 0.3
    assert abs(state.attitude_rad[0]) < math.radians(1.0)


def test_state_frames_and_units(start_pose: Pose) -> None:
    plane = Aircraft()
    plane.initialise(start_pose, 30.0)
    s = plane.state()
    assert math.isclose(s.latitude_rad, start_pose.latitude_rad, abs_tol=1e-9)
    assert math.isclose(s.longitude_rad, start_pose.longitude_rad, abs_tol=1e-9)
    assert math.isclose(s.altitude_msl_m, 400.0, abs_tol=1e-6)
    assert math.isclose(s.attitude_rad[2], start_pose.heading_rad, abs_tol=1e-6)
    # NED velocity along the compass heading, in m/s
    north, east, down = s.velocity_ned_m_s
    assert math.isclose(north, 30.0 * math.cos(start_pose.heading_rad), abs_tol=0.05)
    assert math.isclose(east, 30.0 * math.sin(start_pose.heading_rad), abs_tol=0.05)
    assert abs(down) < 0.05
    assert math.isclose(s.airspeed_m_s, 30.0, abs_tol=1e-6)
    # 1 s east-north-east at 30 m/s moves the position by ~30 m
    plane.run(120)
    s1 = plane.state()
    dlat_m = (s1.latitude_rad - s.latitude_rad) * 6_371_000.0
    dlon_m = (s1.longitude_rad - s.longitude_rad) * 6_371_000.0 * math.cos(s.latitude_rad)
    assert math.isclose(math.hypot(dlat_m, dlon_m), 30.0, rel_tol=0.02)
    assert math.isclose(math.atan2(dlon_m, dlat_m), start_pose.heading_rad, abs_tol=0.01)


def test_trim_failure_names_aircraft_speed_and_altitude(start_pose: Pose) -> None:
    plane = Aircraft()
    with pytest.raises(TrimError, match=r"'J3Cub'.*12\.00 m/s.*400\.0 m") as info:
        plane.initialise(start_pose, 12.0)  # far below the J3Cub's stall speed
    assert isinstance(info.value, RuntimeError)
    assert (info.value.model, info.value.airspeed_m_s) == ("J3Cub", 12.0)


def test_steady_wind_starts_trimmed_with_shifted_ground_velocity(start_pose: Pose) -> None:
    wind = WindConfig(wind_north_m_s=-4.0, wind_east_m_s=3.0)
    plane = Aircraft()
    plane.set_wind(wind)
    plane.initialise(start_pose, 30.0)
    s0 = plane.state()
    air = 30.0 * np.array([math.cos(start_pose.heading_rad), math.sin(start_pose.heading_rad)])
    assert np.allclose(s0.velocity_ned_m_s[:2], air + np.array([-4.0, 3.0]), atol=0.05)
    assert math.isclose(s0.airspeed_m_s, 30.0, abs_tol=0.05)
    assert np.allclose(plane.total_wind_ned_m_s(), (-4.0, 3.0, 0.0), atol=1e-9)
    plane.run(5 * 120)
    s1 = plane.state()
    assert abs(s1.altitude_msl_m - 400.0) < 0.5
    assert abs(s1.airspeed_m_s - 30.0) < 0.3


def _turbulent_wind_north(start_pose: Pose, seed: int) -> np.ndarray:
    plane = Aircraft()
    wind = WindConfig(turbulence_severity=3, turbulence_windspeed_20ft_m_s=7.7)
    plane.set_wind(wind, seed=seed)
    plane.initialise(start_pose, 30.0)
    samples = []
    for _ in range(20):
        plane.run(12)
        samples.append(plane.total_wind_ned_m_s()[0])
    return np.asarray(samples)


def test_turbulence_moves_the_air_and_is_seeded(start_pose: Pose) -> None:
    first = _turbulent_wind_north(start_pose, seed=1)
    assert np.std(first) > 0.05
    assert np.array_equal(first, _turbulent_wind_north(start_pose, seed=1))  # repeatable
    assert np.max(np.abs(first - _turbulent_wind_north(start_pose, seed=2))) > 0.05


def test_jsbsim_prints_nothing(capfd: pytest.CaptureFixture[str], start_pose: Pose) -> None:
    plane = Aircraft()
    plane.initialise(start_pose, 30.0)
    with pytest.raises(TrimError):
        plane.initialise(start_pose, 12.0)  # JSBSim's trim complains on the console
    plane.run(10)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_trim_table_is_monotonic_in_elevator_and_cached() -> None:
    speeds = [20.0, 24.0, 28.0, 32.0, 36.0, 40.0]
    table = trim_table("J3Cub", 400.0, speeds)
    assert table.airspeed_m_s.tolist() == speeds
    # faster needs less nose-up elevator (+ is nose down) and less pitch
    assert np.all(np.diff(table.elevator) > 0.0)
    assert np.all(np.diff(table.pitch_rad) < 0.0)
    assert trim_table("J3Cub", 410.0, speeds) is table  # same 50 m altitude bucket


def test_bad_pose_rejected() -> None:
    with pytest.raises(ValueError, match="latitude"):
        Pose(math.nan, 0.0, 400.0, 0.0)
    with pytest.raises(ValueError, match="latitude"):
        Pose(2.0, 0.0, 400.0, 0.0)


def test_flown_trim_agrees_with_jsbsim_trim() -> None:
    # two independent ways to level flight give the same controls
    speeds = [24.0, 30.0, 36.0]
    flown = flown_trim_table("J3Cub", 400.0, speeds, load_envelope("J3Cub"))
    jsb = trim_table("J3Cub", 400.0, speeds)
    assert np.allclose(flown.throttle, jsb.throttle, atol=0.01)
    assert np.allclose(flown.elevator, jsb.elevator, atol=0.01)
    assert np.allclose(flown.pitch_rad, jsb.pitch_rad, atol=math.radians(0.2))


def test_fleet_started_from_flown_trim_holds_altitude() -> None:
    fleet = Fleet.from_poses("J3Cub", [Pose(0.5, 0.1, 400.0, 1.0)], 28.0, trim="flown")
    worst = 0.0
    for _ in range(100):
        fleet.step(0.1)
        worst = max(worst, abs(float(fleet.state().altitude_msl_m[0]) - 400.0))
    assert worst < 2.0
    assert abs(float(fleet.state().altitude_msl_m[0]) - 400.0) < 0.5


def test_model_output_directives_are_disabled(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, start_pose: Pose
) -> None:
    # c172x declares a CSV output, which JSBSim writes relative to its root
    # directory (inside the installed wheel); with output disabled nothing is
    # written there or in the working directory.
    csv = DEFAULT_AIRCRAFT_DIR.parent / "JSBout172B.csv"
    existed = csv.exists()
    monkeypatch.chdir(tmp_path)
    try:
        plane = Aircraft("c172x")
        plane.initialise(start_pose, 50.0)
        plane.run(240)
        assert existed or not csv.exists()
        assert list(tmp_path.iterdir()) == []
    finally:
        if not existed and csv.exists():
            csv.unlink()  # do not leave a regression's output in the environment

"""The closed-loop runner's contract: rates, signs, shapes, wind overrides (short flights)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from closed_loop.compare import FlightSummary, acceptance
from closed_loop.mission_fleet import mission_with_wind
from closed_loop.runner import ClosedLoopConfig, fly_mission
from guidance.errors import MissionError
from guidance.gain_cache import designed_gains
from guidance.gain_record import GainDesign
from guidance.mission import Mission, load_mission
from tests.conftest import MISSIONS_DIR


@pytest.fixture(scope="module")
def triangle_j3cub() -> Mission:
    return load_mission(MISSIONS_DIR / "j3cub-triangle.yaml")


@pytest.fixture(scope="module")
def triangle_design(
    triangle_j3cub: Mission, tmp_path_factory: pytest.TempPathFactory
) -> GainDesign:
    return designed_gains(triangle_j3cub, tmp_path_factory.mktemp("gains"))


@pytest.mark.parametrize(
    ("rate_hz", "track"),
    [
        (7.0, "course"),  # 120 / 7 is not a whole number of JSBSim steps
        (0.0, "course"),
        (float("nan"), "course"),
        (240.0, "course"),  # faster than JSBSim itself
        (10.0, "nose"),  # not a track angle
    ],
)
def test_config_rejects_rates_that_do_not_divide_120_hz_and_unknown_angles(
    rate_hz: float, track: str
) -> None:
    with pytest.raises(ValueError):
        ClosedLoopConfig(guidance_rate_hz=rate_hz, track_angle=track)  # type: ignore[arg-type]


def test_a_kinematic_only_mission_cannot_be_flown(triangle: Mission, tmp_path: Path) -> None:
    design = designed_gains(triangle, tmp_path)
    with pytest.raises(MissionError, match="aircraft: missing"):
        fly_mission(triangle, design)


def test_short_flight_histories_and_turn_sign(
    triangle_j3cub: Mission, triangle_design: GainDesign
) -> None:
    """20 s at 5 Hz: (T, n, ...) histories; the aircraft turn the way the law's ENU omega says.

    The law's omega is counter-clockwise positive, the autopilot's turn rate clockwise
    positive: a sign slip at that boundary would turn every aircraft the wrong way.
    """
    mission = dataclasses.replace(triangle_j3cub, duration_s=20.0)
    run = fly_mission(mission, triangle_design, ClosedLoopConfig(guidance_rate_hz=5.0))
    h = run.history
    n = mission.agent_count
    assert h.times_s.shape == (101,)
    np.testing.assert_allclose(np.diff(h.times_s), 0.2, atol=1e-9)
    for name in ("poses", "position_enu_m", "commanded", "achieved", "directions", "wind_ned_m_s"):
        assert getattr(h, name).shape[:2] == (101, n), name
    for name in ("altitude_error_m", "bank_rad", "heading_yaw_rad", "course_yaw_rad"):
        assert getattr(h, name).shape == (101, n), name
    # Start: at the mission's initial poses (ENU), at its altitude.
    np.testing.assert_allclose(h.poses[0, :, :2], mission.initial.poses[:, :2], atol=0.05)
    assert np.max(np.abs(h.altitude_error_m[0])) < 0.05
    # The commanded turns in the first 4 s are large (the starts point away from p):
    # the achieved ENU heading rate has the same sign and follows within the lag.
    early = h.times_s <= 4.0
    cmd = h.commanded[early, :, 1]
    ach = h.achieved[early, :, 1]
    strong = np.abs(cmd).mean(axis=0) > 0.05
    assert strong.sum() >= 3
    assert np.all(np.sign(ach[-1, strong]) == np.sign(cmd[-1, strong]))
    yaw_change = np.unwrap(h.heading_yaw_rad[early], axis=0)[-1] - h.heading_yaw_rad[0]
    assert np.all(np.sign(yaw_change[strong]) == np.sign(cmd.mean(axis=0)[strong]))
    # Over the whole flight the heading rate tracks its command closely.
    error = h.achieved[..., 1] - h.commanded[..., 1]
    assert float(np.sqrt(np.mean(error[h.times_s > 5.0] ** 2))) < 0.02
    # The bank follows phi = atan(omega V / g) in steady turning: same sign as the ENU
    # turn rate with the opposite sign (right wing down is a clockwise turn).
    turning = np.abs(h.achieved[..., 1]) > 0.08
    assert np.all(np.sign(h.bank_rad[turning]) == -np.sign(h.achieved[..., 1][turning]))


def test_wind_override_replaces_fields_and_keeps_the_rest(triangle_j3cub: Mission) -> None:
    windy = mission_with_wind(triangle_j3cub, north_m_s=-4.0, turbulence_severity=3)
    assert windy.wind is not None and windy.wind.turbulence is not None
    assert (windy.wind.north_m_s, windy.wind.east_m_s) == (-4.0, 0.0)
    assert windy.wind.turbulence.severity == 3
    assert windy.wind.turbulence.windspeed_20ft_m_s == pytest.approx(7.7)
    assert windy.formation is triangle_j3cub.formation
    calm_again = mission_with_wind(windy, turbulence_severity=0)
    assert calm_again.wind is not None and calm_again.wind.turbulence is None
    assert calm_again.wind.north_m_s == -4.0
    with pytest.raises(MissionError, match="severity"):
        mission_with_wind(triangle_j3cub, turbulence_severity=8)
    with pytest.raises(MissionError, match="finite"):
        mission_with_wind(triangle_j3cub, east_m_s=float("inf"))


@pytest.mark.parametrize(
    ("converged_at_s", "altitude_m", "track_deg", "expected"),
    [
        (100.0, 0.6, 0.001, (True, True, True)),
        (None, 0.6, 0.001, (False, True, True)),  # never stayed below 2 %
        (100.0, 5.01, 0.001, (True, False, True)),  # 1 cm outside the altitude band
        (100.0, 5.0, 2.0, (True, True, True)),  # both bands are inclusive
        (100.0, 0.6, 2.01, (True, True, False)),
    ],
)
def test_acceptance_applies_the_issue_bands(
    converged_at_s: float | None,
    altitude_m: float,
    track_deg: float,
    expected: tuple[bool, bool, bool],
) -> None:
    summary = FlightSummary(
        convergence_time_band_s=converged_at_s,
        max_altitude_error_m=altitude_m,
        rms_altitude_error_m=0.1,
        max_bank_deg=20.0,
        rms_airspeed_error_m_s=1.0,
        rms_turn_rate_error_rad_s=0.01,
        final_max_track_error_deg=track_deg,
        final_max_nose_heading_error_deg=track_deg,
        final_max_course_error_deg=track_deg,
        mean_relative_error_last_fifth=0.001,
        max_relative_error_last_fifth=0.001,
    )
    a = acceptance(summary)
    assert (a.formation_converged, a.altitude_held, a.heading_aligned) == expected
    assert a.all_met == all(expected)

"""The J3Cub formations converge on JSBSim with the autopilot, as on the unicycle.

The issue's criteria for each flight: formation error below 2 % of the formation's
size within the mission's duration (and to its end), altitude within 5 m of its
command throughout, track angle within 2 deg of p at the end. Each case flies the
whole mission (300 s simulated, a few seconds of wall time).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from closed_loop.compare import (
    ALTITUDE_BAND_M,
    FORMATION_BAND,
    HEADING_BAND_DEG,
    Comparison,
    compare_mission,
)
from closed_loop.mission_fleet import mission_with_wind
from guidance.gain_cache import designed_gains
from guidance.mission import load_mission
from tests.conftest import MISSIONS_DIR


@pytest.fixture(scope="module")
def gains_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("gains")


def _compare(name: str, gains_dir: Path) -> Comparison:
    mission = load_mission(MISSIONS_DIR / f"{name}.yaml")
    return compare_mission(
        mission, designed_gains(mission, gains_dir), rng=np.random.default_rng(0)
    )


def _assert_accepted(c: Comparison) -> None:
    s = c.flight_summary
    duration = c.mission.duration_s
    assert s.convergence_time_band_s is not None, "formation error never stayed below 2 %"
    assert s.convergence_time_band_s < duration
    assert c.flight.metrics.formation_error_fraction < FORMATION_BAND
    assert s.max_altitude_error_m <= ALTITUDE_BAND_M
    assert s.final_max_track_error_deg <= HEADING_BAND_DEG
    assert c.acceptance.all_met


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        "j3cub-triangle",  # free scale, law (2) saturated by (21)
        "j3cub-grid",  # free scale; three aircraft start flying away from p
        "j3cub-triangle-fixed-scale",  # law (9): the edge lengths are held
        "j3cub-grid-fixed-scale",
    ],
)
def test_j3cub_formation_converges_in_calm_air(name: str, gains_dir: Path) -> None:
    c = _compare(name, gains_dir)
    _assert_accepted(c)
    # Calm air holds the formation far tighter than the 2 % band: to 1 %, and the
    # unicycle too; the flight takes longer than the unicycle but not twice as long.
    u, f = c.unicycle.metrics, c.flight.metrics
    assert u.convergence_time_s is not None and f.convergence_time_s is not None
    assert f.convergence_time_s < 2.0 * u.convergence_time_s
    assert f.formation_error_fraction < 1e-3
    assert c.flight_summary.max_altitude_error_m < 1.0
    # Nose and track agree without wind (up to sideslip).
    assert c.flight_summary.final_max_nose_heading_error_deg < 0.1
    if c.mission.scale_term is not None:
        assert f.fitted_scale == pytest.approx(1.0, abs=1e-12)  # the fit keeps the scale
        assert f.max_edge_length_error_fraction < 1e-3


@pytest.mark.slow
def test_j3cub_triangle_converges_in_steady_wind_and_crabs_by_the_crosswind(
    gains_dir: Path,
) -> None:
    """5 m/s wind, 4 m/s of it across the eastbound track: the ground track follows p,
    the nose is turned into the wind by the crab angle asin(4 / 30)."""
    c = _compare("j3cub-triangle-wind", gains_dir)
    _assert_accepted(c)
    assert c.flight.metrics.formation_error_fraction < 1e-3
    wind = c.mission.wind
    assert wind is not None
    p = c.flight.history.directions[-1, 0]
    crosswind_m_s = abs(-p[1] * wind.east_m_s + p[0] * wind.north_m_s)
    crab_deg = np.rad2deg(np.arcsin(crosswind_m_s / c.mission.law.speed_m_s))
    assert crab_deg == pytest.approx(7.66, abs=0.01)
    assert c.flight_summary.final_max_nose_heading_error_deg == pytest.approx(crab_deg, abs=0.3)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_j3cub_fixed_scale_triangle_in_light_turbulence_holds_altitude_and_track(
    seed: int, gains_dir: Path
) -> None:
    """Light turbulence (severity 1, gusts of about 0.7 m/s RMS, independent per aircraft)
    in a 5 m/s wind, on the fixed-scale triangle.

    What holds: altitude within 5 m throughout and the track within 2 deg of p at the
    end, as in calm air; the edges keep their length on average. What does not: the
    issue's 2 % formation band. Gusts move each aircraft over ground while its
    autopilot holds airspeed, and the formation law, whose slowest mode is about
    0.1 1/s, lets them drift by metres: measured over seeds 0-3, the mean error over
    the last fifth of the run is 1.8-2.7 % of the size (1.6-2.3 m), its maximum
    3.4-6.8 % (docs/compare.md). The bands below hold for every seed measured.
    """
    mission = mission_with_wind(
        load_mission(MISSIONS_DIR / "j3cub-triangle-fixed-scale.yaml"),
        north_m_s=-4.0,
        east_m_s=3.0,
        turbulence_severity=1,
        turbulence_windspeed_20ft_m_s=7.7,
    )
    c = compare_mission(
        mission, designed_gains(mission, gains_dir), rng=np.random.default_rng(seed)
    )
    s = c.flight_summary
    assert s.max_altitude_error_m <= ALTITUDE_BAND_M
    assert s.final_max_track_error_deg <= HEADING_BAND_DEG
    assert s.mean_relative_error_last_fifth < 0.04
    assert s.max_relative_error_last_fifth < 0.10
    desired_mean_edge_m = float(np.mean(mission.scale_term.edge_distances_m))  # type: ignore[union-attr]
    assert c.flight.metrics.mean_edge_length_m == pytest.approx(desired_mean_edge_m, rel=0.03)
    gust = c.flight.history.wind_ned_m_s - c.flight.history.wind_ned_m_s.mean(axis=0)
    assert 0.3 < float(np.std(gust[..., :2])) < 1.2  # the turbulence is on, and light


@pytest.mark.slow
def test_j3cub_triangle_follows_a_route_round_a_corner_and_forms_again(gains_dir: Path) -> None:
    """East for 3.3 km, then north: every aircraft moves to the second leg from its own
    position, the formation breaks at the corner and forms again on the new leg."""
    c = _compare("j3cub-triangle-route", gains_dir)
    h = c.flight.history
    np.testing.assert_allclose(h.directions[0], np.broadcast_to([1.0, 0.0], (6, 2)))
    np.testing.assert_allclose(h.directions[-1], np.broadcast_to([0.0, 1.0], (6, 2)), atol=1e-12)
    on_second_leg = h.directions[..., 1] > 0.5
    turned_s = h.times_s[np.argmax(on_second_leg, axis=0)]  # (n,) when each took the corner
    assert 90.0 < turned_s.min() < turned_s.max() < 115.0
    after = h.times_s > turned_s.min()
    assert np.max(c.flight.fit.relative_error[after]) > 0.3  # the corner breaks the formation
    _assert_accepted(c)  # and it forms again, heading north
    assert c.flight_summary.convergence_time_band_s is not None
    assert c.flight_summary.convergence_time_band_s > turned_s.max()

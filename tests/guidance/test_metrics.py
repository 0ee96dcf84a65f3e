"""Formation fit and convergence time against closed-form cases."""

from __future__ import annotations

import numpy as np
import pytest

from guidance.formation import Formation
from guidance.metrics import (
    ClosestApproach,
    closest_approach,
    convergence_time_s,
    fit_formation,
    heading_error_rad,
)

SQUARE = Formation.from_positions([[0, 0], [10, 0], [10, 10], [0, 10]])


def test_a_similar_copy_has_zero_error_and_its_scale() -> None:
    angle = 0.7
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moved = 2.5 * SQUARE.positions_m @ rot.T + [100.0, -40.0]
    fit = fit_formation(moved, SQUARE, fit_scale=True)
    assert fit.error_m[0] == pytest.approx(0.0, abs=1e-9)
    assert fit.scale[0] == pytest.approx(2.5)
    # Without the scale fit the same copy is far off: its residual is the size difference.
    fixed = fit_formation(moved, SQUARE, fit_scale=False)
    assert fixed.error_m[0] == pytest.approx(1.5 * SQUARE.size_m())


def test_one_displaced_agent_gives_the_least_squares_residual() -> None:
    # Moving one corner of four by d (fixed scale, no rotation gain possible for a
    # small d to first order): the RMS residual is about d * sqrt(3/4) / 2.
    d = 0.01
    moved = SQUARE.positions_m.copy()
    moved[0, 0] -= d
    fit = fit_formation(moved, SQUARE, fit_scale=False)
    # Translation absorbs d/4 of it; rotation about the centroid absorbs part of the rest.
    assert 0.0 < fit.error_m[0] < d * np.sqrt(3.0) / 4.0 + 1e-12


def test_convergence_time_is_when_it_stays_below() -> None:
    t = np.arange(6.0)
    assert convergence_time_s(t, [1, 0.5, 0.001, 0.5, 0.001, 0.001]) == 4.0
    assert convergence_time_s(t, [1, 1, 1, 1, 1, 0.5]) is None
    assert convergence_time_s(t, [0.0] * 6) == 0.0


def test_heading_error_wraps() -> None:
    err = heading_error_rad(np.array([np.pi - 0.1]), np.array([[-1.0, 0.0]]))
    assert float(err[0]) == pytest.approx(-0.1)


def test_the_closest_approach_names_the_sample_and_pair_and_skips_missing_positions() -> None:
    # Agents 0 and 2 come within 3 m at sample 1; agent 1's position at sample 2 is missing
    # (NaN), where it would be 1 m from agent 0.
    q = np.array(
        [
            [[0.0, 0.0], [50.0, 0.0], [0.0, 20.0]],
            [[0.0, 0.0], [40.0, 0.0], [0.0, 3.0]],
            [[0.0, 0.0], [np.nan, 1.0], [0.0, 9.0]],
        ]
    )
    assert closest_approach(q) == ClosestApproach(3.0, 1, (0, 2))
    assert closest_approach(q[:, :1]) is None
    assert closest_approach(np.full((2, 2, 2), np.nan)) is None

"""Unit conversions: exact reference values and round trips."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from fdm import units

finite = st.floats(min_value=-1e9, max_value=1e9, allow_nan=False)


def test_reference_values() -> None:
    # definitions: international foot, knot, pound-force; slug = lbf s^2 / ft
    assert units.ft_to_m(1.0) == 0.3048
    assert math.isclose(units.kt_to_m_s(1.0), 0.514444444, rel_tol=1e-9)
    assert math.isclose(units.lbf_to_n(1.0), 4.4482216152605, rel_tol=1e-15)
    assert math.isclose(units.slug_to_kg(1.0), 4.4482216152605 / 0.3048, rel_tol=1e-12)
    assert math.isclose(units.fps_to_m_s(100.0), 30.48, rel_tol=1e-15)
    assert math.isclose(units.deg_to_rad(180.0), math.pi, rel_tol=1e-15)
    assert math.isclose(units.slug_ft2_to_kg_m2(1.0), 1.3558179483314, rel_tol=1e-10)


@given(finite)
def test_length_round_trip(x: float) -> None:
    assert math.isclose(units.m_to_ft(units.ft_to_m(x)), x, rel_tol=1e-12, abs_tol=1e-9)


@given(finite)
def test_speed_round_trips(x: float) -> None:
    assert math.isclose(units.m_s_to_fps(units.fps_to_m_s(x)), x, rel_tol=1e-12, abs_tol=1e-9)
    assert math.isclose(units.m_s_to_kt(units.kt_to_m_s(x)), x, rel_tol=1e-12, abs_tol=1e-9)


@given(finite)
def test_angle_and_mass_round_trips(x: float) -> None:
    assert math.isclose(units.rad_to_deg(units.deg_to_rad(x)), x, rel_tol=1e-12, abs_tol=1e-9)
    assert math.isclose(units.kg_to_slug(units.slug_to_kg(x)), x, rel_tol=1e-12, abs_tol=1e-9)

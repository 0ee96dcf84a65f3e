"""JSBSim's imperial units converted to SI: the one place where this happens.

JSBSim reports lengths in feet, speeds in feet per second (and knots for some
inputs), masses in slugs, forces in pounds-force and many angles in degrees.
Everything else in :mod:`fdm` works in SI units and radians; every conversion
between the two goes through a function of this module.
"""

from __future__ import annotations

import math

FT_TO_M: float = 0.3048
"""Metres per international foot (exact)."""

KT_TO_M_S: float = 1852.0 / 3600.0
"""Metres per second per knot (exact)."""

SLUG_TO_KG: float = 14.593902937206364
"""Kilograms per slug (lbf s^2 / ft)."""

LBF_TO_N: float = 4.4482216152605
"""Newtons per pound-force (exact)."""

SLUG_FT2_TO_KG_M2: float = SLUG_TO_KG * FT_TO_M * FT_TO_M
"""kg m^2 per slug ft^2 (moments of inertia)."""


def ft_to_m(value_ft: float) -> float:
    """Feet to metres."""
    return value_ft * FT_TO_M


def m_to_ft(value_m: float) -> float:
    """Metres to feet."""
    return value_m / FT_TO_M


def fps_to_m_s(value_fps: float) -> float:
    """Feet per second to metres per second."""
    return value_fps * FT_TO_M


def m_s_to_fps(value_m_s: float) -> float:
    """Metres per second to feet per second."""
    return value_m_s / FT_TO_M


def kt_to_m_s(value_kt: float) -> float:
    """Knots to metres per second."""
    return value_kt * KT_TO_M_S


def m_s_to_kt(value_m_s: float) -> float:
    """Metres per second to knots."""
    return value_m_s / KT_TO_M_S


def deg_to_rad(value_deg: float) -> float:
    """Degrees to radians."""
    return math.radians(value_deg)


def rad_to_deg(value_rad: float) -> float:
    """Radians to degrees."""
    return math.degrees(value_rad)


def slug_to_kg(value_slug: float) -> float:
    """Slugs to kilograms."""
    return value_slug * SLUG_TO_KG


def kg_to_slug(value_kg: float) -> float:
    """Kilograms to slugs."""
    return value_kg / SLUG_TO_KG


def lbf_to_n(value_lbf: float) -> float:
    """Pounds-force to newtons."""
    return value_lbf * LBF_TO_N


def slug_ft2_to_kg_m2(value_slug_ft2: float) -> float:
    """Moment of inertia, slug ft^2 to kg m^2."""
    return value_slug_ft2 * SLUG_FT2_TO_KG_M2

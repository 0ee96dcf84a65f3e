"""Fixtures for the fdm tests: one J3Cub, reused where a test only reads it."""

from __future__ import annotations

import math

import pytest

from fdm.aircraft import Aircraft, Pose

START = Pose(
    latitude_rad=math.radians(30.0),
    longitude_rad=math.radians(-97.0),
    altitude_msl_m=400.0,
    heading_rad=math.radians(40.0),
)
"""A start pose at 400 m MSL, heading 040."""


@pytest.fixture(scope="module")
def j3cub() -> Aircraft:
    """A loaded J3Cub, not yet initialised (module scope: do not fly it)."""
    return Aircraft("J3Cub")


@pytest.fixture
def start_pose() -> Pose:
    """The standard start pose."""
    return START

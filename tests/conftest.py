"""Shared fixtures: the paper's formations and missions."""

from __future__ import annotations

from pathlib import Path

import pytest

from guidance.mission import Mission, load_mission

MISSIONS_DIR = Path(__file__).resolve().parent.parent / "missions"
PAPER_MISSIONS = ("triangle", "triangle-fixed-scale", "grid", "grid-fixed-scale")


@pytest.fixture(params=PAPER_MISSIONS)
def paper_mission(request: pytest.FixtureRequest) -> Mission:
    """Each of the paper's four runs."""
    return load_mission(MISSIONS_DIR / f"{request.param}.yaml")


@pytest.fixture
def triangle() -> Mission:
    """The paper's triangle of 6 (free scale)."""
    return load_mission(MISSIONS_DIR / "triangle.yaml")


@pytest.fixture
def grid() -> Mission:
    """The paper's square grid of 9 (free scale)."""
    return load_mission(MISSIONS_DIR / "grid.yaml")

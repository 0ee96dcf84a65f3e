"""Helpers of the study tests: a small study of the paper's triangle, short flights."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

MISSIONS_DIR = Path(__file__).resolve().parent.parent.parent / "missions"


def study_data(**changes: Any) -> dict[str, Any]:
    """A study of 6 short (40 s) unicycle flights of the triangle, with ``changes`` applied."""
    data: dict[str, Any] = {
        "name": "tiny",
        "mission": str(MISSIONS_DIR / "triangle.yaml"),
        "model": "unicycle",
        "flights": 6,
        "seed": 7,
        "flights_per_task": 2,
        "duration_s": 40.0,
        "parameters": {
            "initial": {
                "east_m": [-20.0, 20.0],
                "north_m": [-20.0, 20.0],
                "heading_deg": [0.0, 360.0],
                "min_separation_m": 1.0,
            },
            "gain_scale": {"range": [0.5, 2.0]},
            "speed_m_s": {"values": [3.5, 4.5]},
        },
        "record": {"sample_step_s": 0.5, "worst_flight_figure": False},
    }
    data.update(changes)
    return data


def write_study(folder: Path, data: dict[str, Any]) -> Path:
    path = folder / "study.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path

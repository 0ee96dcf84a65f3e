"""Designed gains are saved with the mission's design hash and reused."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from guidance import gain_design
from guidance.gain_cache import designed_gains
from guidance.gain_file import gains_path
from guidance.mission import Mission


def test_a_mission_is_designed_once(
    triangle: Mission, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = designed_gains(triangle, tmp_path)
    assert gains_path(triangle, tmp_path).exists()

    def no_design(*args: object, **kwargs: object) -> None:
        raise AssertionError("the cached gains should have been used")

    monkeypatch.setattr(gain_design, "design_gains", no_design)
    second = designed_gains(triangle, tmp_path)
    np.testing.assert_array_equal(first.gains.a, second.gains.a)
    assert second.gamma == first.gamma


def test_a_corrupted_cache_is_designed_again(
    triangle: Mission, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    first = designed_gains(triangle, tmp_path)
    path = gains_path(triangle, tmp_path)
    payload = json.loads(path.read_text())
    payload["b_per_s"][0] += 1.0  # no longer satisfies A N = 0
    path.write_text(json.dumps(payload))
    with caplog.at_level(logging.WARNING):
        again = designed_gains(triangle, tmp_path)
    assert "verification" in caplog.text
    np.testing.assert_allclose(again.gains.b, first.gains.b, atol=1e-6)
    path.write_text("{not json")
    assert designed_gains(triangle, tmp_path).gamma == pytest.approx(first.gamma)

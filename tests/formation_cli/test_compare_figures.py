"""The comparison figures: the moving frame (closed form) and that each writes a PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formation_cli.compare_figures import (
    in_moving_frame,
    plot_altitude_and_bank,
    plot_command_tracking,
    plot_formation_error,
    plot_trajectory_overlay,
)
from guidance.graph import SensingGraph

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_agents_flying_at_c_along_p_stand_still_in_the_moving_frame() -> None:
    c_m_s, dt_s = 30.0, 0.1
    times = np.arange(0.0, 10.0 + 1e-9, dt_s)
    p = np.array([np.cos(0.3), np.sin(0.3)])
    start = np.array([[0.0, 0.0], [-100.0, 50.0], [20.0, -80.0]])
    # Exact straight flight, sampled: positions at t are start + c p t.
    positions = start[None] + c_m_s * times[:, None, None] * p[None, None, :]
    poses = np.concatenate([positions, np.full((times.size, 3, 1), 0.3)], axis=2)
    directions = np.broadcast_to(p, (times.size, 3, 2))
    moved = in_moving_frame(times, poses, directions, c_m_s)
    np.testing.assert_allclose(
        moved[..., :2], np.broadcast_to(start, moved[..., :2].shape), atol=1e-9
    )
    np.testing.assert_array_equal(moved[..., 2], poses[..., 2])
    # An agent 10 % faster drifts ahead along p by 0.1 c t.
    faster = poses.copy()
    faster[..., :2] = start[None] + 1.1 * c_m_s * times[:, None, None] * p[None, None, :]
    drift = in_moving_frame(times, faster, directions, c_m_s)[-1, :, :2] - start
    np.testing.assert_allclose(drift, np.broadcast_to(0.1 * c_m_s * 10.0 * p, (3, 2)), atol=1e-9)


def test_each_comparison_figure_is_a_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 20.0, 41)
    poses = rng.normal(size=(41, 3, 3)) * 10.0
    commands = np.stack([np.full((41, 3), 30.0), rng.normal(size=(41, 3)) * 0.05], axis=2)
    graph = SensingGraph.from_edges(3, [[0, 1], [1, 2], [0, 2]])
    plot_trajectory_overlay(tmp_path / "a.png", poses, poses + 1.0, graph, "t")
    plot_formation_error(tmp_path / "b.png", {"x": (t, np.exp(-t)), "y": (t, np.exp(-t / 2))}, "t")
    plot_command_tracking(tmp_path / "c.png", t, commands, t, commands, commands + 0.1, "t")
    plot_altitude_and_bank(tmp_path / "d.png", t, rng.normal(size=(41, 3)), commands[..., 1], "t")
    for name in "abcd":
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == PNG_MAGIC

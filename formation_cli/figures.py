"""Figures of a run, written as PNG: trajectories, snapshots like the paper's Figs. 4-7,
formation error and commands over time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on the machines this runs on

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from numpy.typing import NDArray

from guidance.graph import SensingGraph

FloatArray = NDArray[np.float64]

SNAPSHOT_FRACTIONS = (0.0, 0.2, 0.4, 0.7, 1.0)
"""Instants of the trajectory figure's aircraft markers, as fractions of the run."""


def snapshot_instants_s(duration_s: float, convergence_s: float | None) -> tuple[float, ...]:
    """Five instants that show the formation forming (the paper shows five).

    0, a quarter, half and all of the convergence time, and the end; fractions
    of the run when it did not converge.
    """
    if convergence_s is None or convergence_s <= 0:
        return tuple(f * duration_s for f in SNAPSHOT_FRACTIONS)
    tc = min(convergence_s, duration_s)
    return (0.0, 0.25 * tc, 0.5 * tc, tc, duration_s)


def _draw_aircraft(ax: Axes, poses: FloatArray, size_m: float, colours: list[str]) -> None:
    """Heading-oriented triangles at poses (n, 3) [east, north, yaw_enu]."""
    shape = np.array([[1.0, 0.0], [-0.6, 0.45], [-0.3, 0.0], [-0.6, -0.45]]) * size_m
    for k, (x, y, yaw) in enumerate(poses):
        c, s = np.cos(yaw), np.sin(yaw)
        pts = shape @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.fill(pts[:, 0], pts[:, 1], color=colours[k % len(colours)], zorder=3)


def _draw_graph(ax: Axes, positions: FloatArray, graph: SensingGraph) -> None:
    for i, j in graph.edges:
        ax.plot(*positions[[i, j]].T, color="0.6", lw=1.0, zorder=1)


def _colours(n: int) -> list[str]:
    cmap = plt.get_cmap("tab10")
    return [matplotlib.colors.to_hex(cmap(k % 10)) for k in range(n)]


def plot_trajectories(
    path: Path, times_s: FloatArray, poses: FloatArray, graph: SensingGraph, title: str
) -> None:
    """The whole paths (T, n, 3) with aircraft at five instants and the graph at the end."""
    n = poses.shape[1]
    colours = _colours(n)
    fig, ax = plt.subplots(figsize=(10, 5))
    extent = float(np.ptp(poses[..., :2].reshape(-1, 2), axis=0).max())
    for k in range(n):
        ax.plot(poses[:, k, 0], poses[:, k, 1], color=colours[k], lw=0.8, label=f"agent {k}")
    for fraction in SNAPSHOT_FRACTIONS:
        idx = min(round(fraction * (len(times_s) - 1)), len(times_s) - 1)
        _draw_aircraft(ax, poses[idx], 0.012 * extent, colours)
    _draw_graph(ax, poses[-1, :, :2], graph)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="best", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_snapshots(
    path: Path,
    times_s: FloatArray,
    poses: FloatArray,
    graph: SensingGraph,
    title: str,
    instants_s: tuple[float, ...],
) -> None:
    """Panels as the paper's Figs. 4-7: the agents at ``instants_s``, the graph in the last."""
    n = poses.shape[1]
    colours = _colours(n)
    indices = [int(np.argmin(np.abs(times_s - t))) for t in instants_s]
    fig, axes = plt.subplots(1, len(indices), figsize=(3 * len(indices), 3.6))
    spread = max(float(np.ptp(poses[idx, :, :2], axis=0).max()) for idx in indices)
    half = 0.6 * spread + 1e-9
    trail = max(1, len(times_s) // 80)
    for ax, idx, label in zip(axes, indices, "abcdefghij", strict=False):
        centre = poses[idx, :, :2].mean(axis=0)
        lo = max(0, idx - trail)
        for k in range(n):
            ax.plot(poses[lo : idx + 1, k, 0], poses[lo : idx + 1, k, 1], color=colours[k], lw=0.8)
        _draw_aircraft(ax, poses[idx], 0.06 * half, colours)
        if idx == indices[-1]:
            _draw_graph(ax, poses[idx, :, :2], graph)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.set_title(f"({label}) t = {times_s[idx]:.0f} s", fontsize=9)
        ax.set_xlabel("east (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("north (m)", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_time_series(
    path: Path,
    times_s: FloatArray,
    relative_error: FloatArray,
    commands: FloatArray,
    title: str,
    achieved: FloatArray | None = None,
    time_label: str = "time (s)",
) -> None:
    """Formation error (fraction of size), v and omega of each agent over time.

    commands: (T, n, 2) [v_m_s, omega_rad_s]; achieved: the same, measured, or None.
    ``time_label``: the time axis' label, naming its clock where that matters.
    """
    n = commands.shape[1]
    colours = _colours(n)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    axes[0].semilogy(times_s, np.maximum(relative_error, 1e-16), color="k")
    axes[0].axhline(0.01, color="r", ls="--", lw=0.8, label="1 % of size")
    axes[0].set_ylabel("formation error / size")
    axes[0].legend(fontsize=8)
    for k in range(n):
        axes[1].plot(times_s, commands[:, k, 0], color=colours[k], lw=0.8)
        axes[2].plot(times_s, commands[:, k, 1], color=colours[k], lw=0.8)
        if achieved is not None:
            axes[1].plot(times_s, achieved[:, k, 0], color=colours[k], lw=0.6, ls=":")
            axes[2].plot(times_s, achieved[:, k, 1], color=colours[k], lw=0.6, ls=":")
    axes[1].set_ylabel("v (m/s)")
    axes[2].set_ylabel("omega (rad/s)")
    axes[2].set_xlabel(time_label)
    if achieved is not None:
        axes[1].set_title("commanded (solid) and achieved (dotted)", fontsize=9)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

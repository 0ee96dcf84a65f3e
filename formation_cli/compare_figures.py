"""Figures of ``formation compare``: the unicycle against the JSBSim flight, as PNG.

The single-run figures (trajectories, snapshots) come from formation_cli.figures;
this module adds the side-by-side ones. Frames: ENU positions in m, ENU yaw
rates (counter-clockwise positive) in rad/s.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on the machines this runs on

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from formation_cli.figures import _colours, _draw_aircraft, _draw_graph
from guidance.graph import SensingGraph

FloatArray = NDArray[np.float64]


def in_moving_frame(
    times_s: FloatArray, poses: FloatArray, directions: FloatArray, speed_m_s: float
) -> FloatArray:
    """Poses (T, n, 3) relative to a point that starts at the origin and moves at c along p.

    directions: (T, n, 2) unit p of each agent; the point follows their mean. Along p the
    whole run is a few kilometres of straight line; in this frame the formation forming
    is what remains. Yaw is unchanged.
    """
    mean_p = directions.mean(axis=1)  # (T, 2)
    dt = np.diff(times_s, prepend=times_s[0])
    offset = np.cumsum(speed_m_s * mean_p * dt[:, None], axis=0)
    moved = poses.copy()
    moved[..., :2] -= offset[:, None, :]
    return moved


def plot_trajectory_overlay(
    path: Path,
    unicycle_poses: FloatArray,
    flight_poses: FloatArray,
    graph: SensingGraph,
    title: str,
    frame_label: str = "east (m)",
) -> None:
    """Both runs' paths (T, n, 3) on one map: unicycle dashed, JSBSim solid, graph at the end.

    Pass poses in_moving_frame for a readable figure (and a frame_label that says so).
    """
    n = flight_poses.shape[1]
    colours = _colours(n)
    fig, ax = plt.subplots(figsize=(10, 6))
    both = np.concatenate([unicycle_poses[..., :2], flight_poses[..., :2]], axis=0)
    extent = float(np.ptp(both.reshape(-1, 2), axis=0).max())
    for k in range(n):
        ax.plot(*unicycle_poses[:, k, :2].T, color=colours[k], lw=0.8, ls="--")
        ax.plot(*flight_poses[:, k, :2].T, color=colours[k], lw=0.9, label=f"agent {k}")
    _draw_aircraft(ax, flight_poses[0], 0.015 * extent, colours)
    _draw_aircraft(ax, flight_poses[-1], 0.015 * extent, colours)
    _draw_aircraft(ax, unicycle_poses[-1], 0.015 * extent, colours)
    _draw_graph(ax, flight_poses[-1, :, :2], graph)
    _draw_graph(ax, unicycle_poses[-1, :, :2], graph)
    ax.set_aspect("equal")
    ax.set_xlabel(frame_label)
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title}\nunicycle dashed, JSBSim solid", fontsize=10)
    ax.legend(fontsize=7, loc="best", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_formation_error(
    path: Path,
    series: dict[str, tuple[FloatArray, FloatArray]],
    title: str,
    bands: tuple[float, ...] = (0.01, 0.02),
) -> None:
    """Relative formation error (error / size) over time, one line per run.

    series: name -> (times_s (T,), relative_error (T,)); bands: horizontal lines at
    these fractions of the formation's size.
    """
    fig, ax = plt.subplots(figsize=(9, 4))
    for name, (times, relative) in series.items():
        ax.semilogy(times, np.maximum(relative, 1e-16), lw=1.0, label=name)
    for band, style in zip(bands, ("--", ":", "-."), strict=False):
        ax.axhline(band, color="r", ls=style, lw=0.8, label=f"{100 * band:g} % of size")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("formation error / size")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_command_tracking(
    path: Path,
    unicycle_times_s: FloatArray,
    unicycle_commands: FloatArray,
    flight_times_s: FloatArray,
    commanded: FloatArray,
    achieved: FloatArray,
    title: str,
) -> None:
    """Airspeed and turn rate per agent: unicycle (left), JSBSim commanded and achieved (right).

    unicycle_commands, commanded, achieved: (T, n, 2) [v_m_s, omega_rad_s] (ENU yaw rate).
    On the unicycle the command is the motion; on JSBSim, solid is the law's command
    and dotted what the aircraft did (true airspeed, heading rate).
    """
    n = commanded.shape[1]
    colours = _colours(n)
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True, sharey="row")
    for k in range(n):
        axes[0, 0].plot(unicycle_times_s, unicycle_commands[:, k, 0], color=colours[k], lw=0.8)
        axes[1, 0].plot(unicycle_times_s, unicycle_commands[:, k, 1], color=colours[k], lw=0.8)
        axes[0, 1].plot(flight_times_s, commanded[:, k, 0], color=colours[k], lw=0.8)
        axes[1, 1].plot(flight_times_s, commanded[:, k, 1], color=colours[k], lw=0.8)
        axes[0, 1].plot(flight_times_s, achieved[:, k, 0], color=colours[k], lw=0.7, ls=":")
        axes[1, 1].plot(flight_times_s, achieved[:, k, 1], color=colours[k], lw=0.7, ls=":")
    axes[0, 0].set_title("unicycle: commanded = flown", fontsize=9)
    axes[0, 1].set_title("JSBSim: commanded (solid), achieved (dotted)", fontsize=9)
    axes[0, 0].set_ylabel("airspeed (m/s)")
    axes[1, 0].set_ylabel("turn rate, ENU (rad/s)")
    axes[1, 0].set_xlabel("time (s)")
    axes[1, 1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_altitude_and_bank(
    path: Path,
    times_s: FloatArray,
    altitude_error_m: FloatArray,
    bank_rad: FloatArray,
    title: str,
    altitude_band_m: float = 5.0,
) -> None:
    """Altitude error (T, n) in m and bank angle (T, n) in rad (plotted in deg) of each aircraft."""
    n = altitude_error_m.shape[1]
    colours = _colours(n)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k in range(n):
        axes[0].plot(times_s, altitude_error_m[:, k], color=colours[k], lw=0.8)
        axes[1].plot(times_s, np.rad2deg(bank_rad[:, k]), color=colours[k], lw=0.8)
    for sign in (-1.0, 1.0):
        axes[0].axhline(sign * altitude_band_m, color="r", ls="--", lw=0.8)
    axes[0].set_ylabel("altitude - command (m)")
    axes[1].set_ylabel("bank (deg, right down +)")
    axes[1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

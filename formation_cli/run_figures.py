"""Figures of a MAVLink run (``formation run``): trajectories and snapshots as the kinematic
figures draw them, and what those do not cover: formation error, commanded against
achieved airspeed and turn rate per UAV, altitude. All from the run's evaluation
(:mod:`formation_cli.flight_evaluation`), on the autopilot clock of system id 1."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from formation_cli.compare_figures import plot_formation_error
from formation_cli.figures import plot_snapshots, plot_trajectories, snapshot_instants_s
from formation_cli.flight_evaluation import FlightReport
from guidance.metrics import CONVERGENCE_FRACTION
from guidance.mission import Mission

FloatArray = NDArray[np.float64]


def _colours(n: int) -> list[str]:
    cmap = plt.get_cmap("tab10")
    return [matplotlib.colors.to_hex(cmap(k % 10)) for k in range(n)]


def plot_tracking(
    path: Path, times_s: FloatArray, commanded: FloatArray, achieved: FloatArray, title: str
) -> None:
    """Commanded (solid) and achieved (dotted) airspeed and turn rate, one row per UAV.

    commanded, achieved: (T, n, 2) [v_m_s, omega_rad_s]; NaN where not steering.
    """
    n = commanded.shape[1]
    colours = _colours(n)
    fig, axes = plt.subplots(n, 2, figsize=(10, 1.6 * n + 1), sharex=True, squeeze=False)
    for k in range(n):
        for col, label in ((0, "v (m/s)"), (1, "omega (rad/s)")):
            ax = axes[k, col]
            ax.plot(times_s, commanded[:, k, col], color=colours[k], lw=0.9)
            ax.plot(times_s, achieved[:, k, col], color="k", lw=0.7, ls=":")
            ax.set_ylabel(f"{k}: {label}", fontsize=7)
            ax.tick_params(labelsize=7)
    axes[0, 0].set_title("airspeed: commanded (colour), achieved (dotted)", fontsize=8)
    axes[0, 1].set_title("turn rate (ENU, left positive)", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_altitude(
    path: Path, times_s: FloatArray, altitude_m: FloatArray, target_m: float | None, title: str
) -> None:
    """Altitude (T, n) of each UAV, with the mission's altitude."""
    n = altitude_m.shape[1]
    colours = _colours(n)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for k in range(n):
        ax.plot(times_s, altitude_m[:, k], color=colours[k], lw=0.8, label=f"agent {k}")
    if target_m is not None:
        ax.axhline(target_m, color="0.4", ls="--", lw=0.8, label="mission altitude")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("altitude MSL (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_run(out: Path, mission: Mission, report: FlightReport, title: str) -> None:
    """trajectories, snapshots, formation_error, tracking and altitude .png in ``out``."""
    s = report.series
    t = s.times_s
    plot_trajectories(out / "trajectories.png", t, s.poses, mission.graph, title)
    instants = snapshot_instants_s(float(t[-1]), report.metrics.convergence_time_s)
    plot_snapshots(out / "snapshots.png", t, s.poses, mission.graph, title, instants)
    plot_formation_error(
        out / "formation_error.png",
        {"over MAVLink": (t, report.fit.relative_error)},
        title,
        bands=(CONVERGENCE_FRACTION,),
    )
    commanded = np.stack([s.commanded_airspeed_m_s, s.commanded_turn_rate_enu_rad_s], axis=-1)
    achieved = np.stack([s.airspeed_m_s, s.turn_rate_enu_rad_s], axis=-1)
    plot_tracking(out / "tracking.png", t, commanded, achieved, title)
    target = mission.aircraft.altitude_msl_m if mission.aircraft is not None else None
    plot_altitude(out / "altitude.png", t, s.altitude_msl_m, target, title)

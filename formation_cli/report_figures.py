"""Figures of ``formation report`` beyond those of ``formation sim`` (see figures.py)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on the machines this runs on

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _colours(n: int) -> list[str]:
    cmap = plt.get_cmap("tab10")
    return [matplotlib.colors.to_hex(cmap(k % 10)) for k in range(n)]


def plot_flight(
    path: Path,
    times_s: FloatArray,
    altitude_msl_m: FloatArray,
    neighbour_distance_error_m: FloatArray,
    roll_rad: FloatArray,
    commanded_bank_rad: FloatArray,
    title: str,
    time_label: str = "time (s)",
) -> None:
    """Altitude (T, n), the largest |neighbour-distance error| over edges (T, m), and
    roll against the commanded bank (T, n) of each agent, over time (T,) s.

    ``time_label``: the time axis' label, naming its clock."""
    n = altitude_msl_m.shape[1]
    colours = _colours(n)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for k in range(n):
        axes[0].plot(times_s, altitude_msl_m[:, k], color=colours[k], lw=0.8, label=f"agent {k}")
        axes[2].plot(times_s, np.rad2deg(roll_rad[:, k]), color=colours[k], lw=0.8)
        axes[2].plot(times_s, np.rad2deg(commanded_bank_rad[:, k]), color=colours[k], lw=0.6,
                     ls="--")  # fmt: skip
    axes[0].set_ylabel("altitude MSL (m)")
    axes[0].legend(fontsize=7, ncol=3, loc="best")
    worst = np.max(np.abs(neighbour_distance_error_m), axis=1)
    axes[1].plot(times_s, worst, color="k", lw=0.9)
    axes[1].set_ylabel("max |d_ij - d*_ij| (m)")
    axes[2].set_ylabel("roll (solid), bank cmd (dashed) (deg)")
    axes[2].set_xlabel(time_label)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

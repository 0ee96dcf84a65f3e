"""Figures of a study: convergence times, success rate against each varied input."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on the machines this runs on

import matplotlib.pyplot as plt
import numpy as np

from studies.summary import StudySummary


def plot_convergence_histogram(path: Path, summary: StudySummary) -> None:
    """Histogram of the converged flights' convergence times."""
    fig, ax = plt.subplots(figsize=(7, 4))
    times = np.array(summary.convergence_times_s)
    if times.size:
        ax.hist(times, bins=min(40, max(5, int(math.sqrt(times.size)))), color="tab:blue")
    ax.set_xlabel("convergence time (s): formation error below 1 % of its size")
    ax.set_ylabel("flights")
    flown = summary.recorded - summary.errors
    ax.set_title(
        f"{summary.name}: {summary.converged} of {flown} converged "
        f"({100 * summary.converged_fraction:.1f} %)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_success_rates(path: Path, summary: StudySummary) -> bool:
    """Success rate against each varied parameter, one panel each; False if none varied."""
    names = [name for name, bins in summary.by_parameter.items() if bins]
    if not names:
        return False
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.5), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        bins = [b for b in summary.by_parameter[name] if b.flights]
        ax.plot([b.centre for b in bins], [100 * b.success_rate for b in bins], "o-")
        for b in bins:
            ax.annotate(str(b.flights), (b.centre, 100 * b.success_rate), fontsize=7)
        ax.set_xlabel(name)
        ax.set_ylabel("converged (%)")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{summary.name}: converged (labels: flights per bin)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True

"""Figure of a tuning search: the objective of every candidate, and where they lay."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on the machines this runs on

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import NullFormatter

from studies.tune import Evaluation


def plot_search(path: Path, evaluations: Sequence[Evaluation], title: str) -> None:
    """Left: objective against evaluation (grid, refinement, best so far); right: the
    candidates in the (gain_scale, turn_gain) plane coloured by objective, log axes."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    index = np.array([e.index for e in evaluations])
    objective = np.array([e.objective_s for e in evaluations])
    for phase, colour in (("grid", "tab:blue"), ("refine", "tab:orange")):
        mask = np.array([e.phase == phase for e in evaluations])
        if mask.any():
            left.scatter(index[mask], objective[mask], s=14, color=colour, label=phase)
    left.step(index, np.minimum.accumulate(objective), where="post", color="k", label="best so far")
    left.axhline(objective[0], color="tab:red", linestyle=":", label="the mission's gains")
    left.set_yscale("log")
    left.set_xlabel("candidate")
    left.set_ylabel("objective: worst flight cost (s)")
    left.legend(fontsize=8)
    gain = np.array([e.gains["gain_scale"] for e in evaluations])
    turn = np.array([e.gains["turn_gain_rad_per_m"] for e in evaluations])
    points = right.scatter(
        gain, turn, c=np.log10(objective), cmap="viridis_r", s=24, edgecolors="none"
    )
    fig.colorbar(points, ax=right, label="log10 objective (s)")
    right.scatter(gain[:1], turn[:1], marker="s", facecolors="none", edgecolors="tab:red", s=90,
                  label="the mission's gains")  # fmt: skip
    k = int(np.argmin(objective))
    right.scatter(gain[k : k + 1], turn[k : k + 1], marker="*", color="tab:red", s=160,
                  label="tuned")  # fmt: skip
    right.set_xscale("log")
    right.set_yscale("log")
    right.xaxis.set_minor_formatter(NullFormatter())  # minor labels overlap on a log axis
    right.set_xlabel("gain_scale")
    right.set_ylabel("turn_gain_rad_per_m (rad/m)")
    right.legend(fontsize=8)
    if not all(math.isfinite(x) for x in objective):
        title += " (some candidates failed)"
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

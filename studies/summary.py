"""A study's summary: how many flights converged, how fast, and against each varied input."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from studies.flights import Row
from studies.spec import StudySpec

RANGE_BINS = 5
"""Bins of a parameter drawn from a range, in the success-rate table and figure."""
PERCENTILES = (50, 90, 99)


@dataclass(frozen=True)
class ParameterBin:
    """Flights whose parameter value fell in one bin (or equalled one value)."""

    label: str
    """The value, or [low, high) of the bin."""
    centre: float
    """Where the bin sits on the parameter's axis."""
    flights: int
    """Flights in the bin that flew (no error)."""
    converged: int
    """Of those, how many converged."""

    @property
    def success_rate(self) -> float:
        """Fraction converged (nan for an empty bin)."""
        return self.converged / self.flights if self.flights else math.nan


@dataclass(frozen=True)
class StudySummary:
    """The numbers a study is judged by."""

    name: str
    model: str
    flights: int
    """Flights in the study."""
    recorded: int
    """Rows on disk (equals flights once the study is complete)."""
    errors: int
    """Flights that failed (a row with an error)."""
    converged: int
    """Flights whose formation error fell and stayed below 1 % of its size."""
    convergence_times_s: tuple[float, ...]
    """Convergence time of every converged flight, s."""
    worst_flight: int | None
    """The flight that did worst: of those that did not converge, the largest final error;
    if all converged, the slowest."""
    nonconverged: tuple[int, ...]
    """Indices of the flights that flew and did not converge."""
    by_parameter: dict[str, tuple[ParameterBin, ...]]
    """Success rate against each varied parameter (``initial`` as the start's spread)."""

    @property
    def converged_fraction(self) -> float:
        """Converged over flown (errors excluded); nan if nothing flew."""
        flown = self.recorded - self.errors
        return self.converged / flown if flown else math.nan

    def as_dict(self) -> dict[str, Any]:
        """Plain data for summary.json."""
        times = np.array(self.convergence_times_s)
        return {
            "name": self.name,
            "model": self.model,
            "flights": self.flights,
            "recorded": self.recorded,
            "errors": self.errors,
            "converged": self.converged,
            "converged_fraction": self.converged_fraction,
            "convergence_time_s": _stats(times),
            "worst_flight": self.worst_flight,
            "nonconverged": list(self.nonconverged),
            "by_parameter": {
                name: [
                    {
                        "bin": b.label,
                        "flights": b.flights,
                        "converged": b.converged,
                        "success_rate": b.success_rate,
                    }
                    for b in bins
                ]
                for name, bins in self.by_parameter.items()
            },
        }

    def to_json(self) -> str:
        """summary.json's text (NaN written as null)."""
        return json.dumps(_nan_to_none(self.as_dict()), indent=2) + "\n"


def _stats(times: np.ndarray) -> dict[str, float | None]:
    if times.size == 0:
        return {"min": None, "mean": None, **{f"p{p}": None for p in PERCENTILES}, "max": None}
    return {
        "min": float(times.min()),
        "mean": float(times.mean()),
        **{f"p{p}": float(np.percentile(times, p)) for p in PERCENTILES},
        "max": float(times.max()),
    }


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return value


def initial_spread_m(row: Row) -> float:
    """RMS distance of the start positions from their centroid, m (nan if not recorded)."""
    poses = json.loads(row["initial_poses"]) if row["initial_poses"] else None
    if not poses:
        return math.nan
    q = np.array(poses, dtype=float)[:, :2]
    return float(np.sqrt(np.mean(np.sum((q - q.mean(axis=0)) ** 2, axis=1))))


def summarize(spec: StudySpec, rows: list[Row]) -> StudySummary:
    """The summary of a study's rows (as engine.ResultStore.rows gives them)."""
    flown = [r for r in rows if not r["error"]]
    converged = [r for r in flown if r["converged"]]
    missed = [r for r in flown if not r["converged"]]
    worst: int | None = None
    if missed:
        worst = int(
            max(missed, key=lambda r: _finite(r["formation_error_fraction"]))["flight_index"]
        )
    elif converged:
        worst = int(max(converged, key=lambda r: r["convergence_time_s"])["flight_index"])
    by_parameter: dict[str, tuple[ParameterBin, ...]] = {}
    if spec.initial is not None:
        by_parameter["initial_spread_m"] = _bins(
            [initial_spread_m(r) for r in flown], [r["converged"] for r in flown], None
        )
    for name, dist in spec.parameters.items():
        by_parameter[name] = _bins(
            [float(r[name]) for r in flown], [r["converged"] for r in flown], dist.values
        )
    return StudySummary(
        name=spec.name,
        model=spec.model,
        flights=spec.flights,
        recorded=len(rows),
        errors=len(rows) - len(flown),
        converged=len(converged),
        convergence_times_s=tuple(float(r["convergence_time_s"]) for r in converged),
        worst_flight=worst,
        nonconverged=tuple(int(r["flight_index"]) for r in missed),
        by_parameter=by_parameter,
    )


def _finite(x: float) -> float:
    return x if math.isfinite(x) else math.inf


def _bins(
    values: list[float], converged: list[bool], discrete: tuple[float, ...] | None
) -> tuple[ParameterBin, ...]:
    v = np.array(values, dtype=float)
    ok = np.array(converged, dtype=bool)
    if discrete is not None:
        return tuple(
            ParameterBin(f"{x:g}", x, int(np.sum(v == x)), int(np.sum(ok & (v == x))))
            for x in sorted(set(discrete))
        )
    finite = v[np.isfinite(v)]
    if finite.size == 0:
        return ()
    low, high = float(finite.min()), float(finite.max())
    if high <= low:
        high = low + 1.0
    edges = np.linspace(low, high, RANGE_BINS + 1)
    index = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, RANGE_BINS - 1)
    return tuple(
        ParameterBin(
            f"[{edges[k]:.3g}, {edges[k + 1]:.3g})",
            float(0.5 * (edges[k] + edges[k + 1])),
            int(np.sum(index == k)),
            int(np.sum(ok & (index == k))),
        )
        for k in range(RANGE_BINS)
    )


def format_summary(summary: StudySummary) -> str:
    """The summary as the command prints it."""
    d = summary.as_dict()
    t = d["convergence_time_s"]
    lines = [
        f"study              {summary.name} ({summary.model} model)",
        f"flights            {summary.recorded} of {summary.flights} recorded, "
        f"{summary.errors} failed (error rows)",
        f"converged          {summary.converged} of {summary.recorded - summary.errors} "
        f"({100 * summary.converged_fraction:.1f} %)",
    ]
    if t["min"] is not None:
        lines.append(
            "convergence time   "
            f"min {t['min']:.1f} s, median {t['p50']:.1f} s, p90 {t['p90']:.1f} s, "
            f"p99 {t['p99']:.1f} s, max {t['max']:.1f} s"
        )
    if summary.worst_flight is not None:
        lines.append(f"worst flight       {summary.worst_flight}")
    for name, bins in summary.by_parameter.items():
        cells = ", ".join(
            f"{b.label}: {100 * b.success_rate:.0f} % of {b.flights}" for b in bins if b.flights
        )
        lines.append(f"success vs {name:<22} {cells}")
    return "\n".join(lines)

"""A mission flown on Dubins unicycles: gains, law, simulation and metrics together."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from guidance.gain_record import GainDesign
from guidance.metrics import FormationFit, RunMetrics, mission_run_metrics
from guidance.mission import Mission, formation_law, refuse_shape_sequence
from guidance.simulator import SimulationResult, simulate


@dataclass(frozen=True, eq=False)
class KinematicRun:
    """A simulated mission and how it did."""

    result: SimulationResult
    """The sampled trajectories and commands."""
    metrics: RunMetrics
    """Final metrics."""
    fit: FormationFit
    """Formation fit at every sample."""


def evaluate(mission: Mission, result: SimulationResult) -> tuple[RunMetrics, FormationFit]:
    """Metrics of a run of ``mission``: scale fitted for the free-scale law only."""
    return mission_run_metrics(
        mission, result.times_s, result.poses, result.commands[..., 0], result.directions
    )


def run_kinematic(
    mission: Mission, design: GainDesign, progress: Callable[[float], None] | None = None
) -> KinematicRun:
    """Simulate ``mission`` with ``design``'s gains on Dubins unicycles."""
    refuse_shape_sequence(mission, "formation sim")
    result = simulate(
        formation_law(mission, design),
        mission.plan,
        mission.initial.poses,
        mission.duration_s,
        mission.step_s,
        mission.integrator,
        progress=progress,
    )
    metrics, fit = evaluate(mission, result)
    return KinematicRun(result, metrics, fit)

"""Flying a shape sequence on the Dubins unicycle.

The gains of every stage come from guidance.gain_cache.stage_designs before the flight;
guidance.mission.sequence_law assembles the law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.errors import check_shape
from guidance.navigation import DirectionPlan
from guidance.shape_sequence import SequenceLaw, StageClock
from guidance.simulator import SimulationResult, unicycle_rates

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SequenceRun:
    """A unicycle flight of a shape sequence."""

    result: SimulationResult
    """Times, poses, commands and directions, as simulate gives them."""
    started_s: FloatArray
    """(S, n) time each stage started for each agent, s (NaN: never; -inf: stage 0)."""
    progress: FloatArray
    """(T, S, n) blend progress of each stage for each agent at each sample."""


def simulate_sequence(
    law: SequenceLaw,
    plan: DirectionPlan,
    initial_poses: ArrayLike,
    duration_s: float,
    step_s: float,
) -> SequenceRun:
    """Fly a sequence on Dubins unicycles with fixed-step RK4, as simulate's rk4.

    The blend progress follows time within the step (the law is evaluated at each RK4
    stage's time); p and the stage starts change between steps, as legs do in simulate.
    """
    if plan.fillet is not None:
        raise ValueError("a shape sequence flies its corners as steps (guidance.corner: step)")
    x = np.array(initial_poses, dtype=float)
    n = law.agent_count
    check_shape("initial_poses", x.shape, (n, 3))
    steps = round(duration_s / step_s)
    times = np.arange(steps + 1, dtype=float) * step_s
    stages = law.sequence.stage_count
    poses = np.empty((steps + 1, n, 3))
    commands = np.empty((steps + 1, n, 2))
    directions = np.empty((steps + 1, n, 2))
    progress = np.empty((steps + 1, stages, n))
    clock = StageClock(law.sequence, n)
    legs = plan.advance(x[:, :2], np.zeros(n, dtype=np.int64))
    clock.update(0.0, legs)

    def rates(state: FloatArray, t: float, p: FloatArray) -> FloatArray:
        return unicycle_rates(state, law.commands(state, p, clock.progress(t)))

    for k in range(steps + 1):
        t = float(times[k])
        p = plan.directions(legs)
        poses[k] = x
        directions[k] = p
        progress[k] = clock.progress(t)
        commands[k] = law.commands(x, p, progress[k])
        if k == steps:
            break
        h = step_s
        k1 = rates(x, t, p)
        k2 = rates(x + 0.5 * h * k1, t + 0.5 * h, p)
        k3 = rates(x + 0.5 * h * k2, t + 0.5 * h, p)
        k4 = rates(x + h * k3, t + h, p)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        legs = plan.advance(x[:, :2], legs)
        clock.update(float(times[k + 1]), legs)
    result = SimulationResult(times, poses, commands, directions)
    return SequenceRun(result, clock.started_s.copy(), progress)

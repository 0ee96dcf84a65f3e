"""Flying a shape sequence: its gains, designed per stage before the flight, and the unicycle.

Each stage's gains come from the gain cache like a mission's own (the cache key is the
design hash, which includes the formation), and are verified against Theorem 1 as every
design is. A stage whose gains cannot be designed is a MissionError naming the file, the
key and the stage, raised before anything flies.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.errors import GainDesignError, MissionError, check_shape
from guidance.gain_cache import designed_gains
from guidance.gain_record import GainDesign
from guidance.mission import Mission, formation_law
from guidance.navigation import DirectionPlan
from guidance.shape_sequence import SequenceLaw, StageClock
from guidance.simulator import SimulationResult, unicycle_rates

FloatArray = NDArray[np.float64]


def stage_mission(mission: Mission, stage: int) -> Mission:
    """``mission`` with stage ``stage``'s formation (for its gains and its metrics)."""
    if mission.shape_sequence is None:
        raise ValueError(f"{mission.source}: the mission has no shape_sequence")
    return dataclasses.replace(
        mission,
        formation=mission.shape_sequence.stages[stage].formation,
        shape_sequence=None,
    )


def stage_designs(
    mission: Mission, cache_dir: Path, design: Callable[[Mission, Path], GainDesign] | None = None
) -> tuple[GainDesign, ...]:
    """The verified gains of every stage (stage 0: the mission's own), from the cache or
    designed now; MissionError naming the file, key and stage when one cannot be."""
    if mission.shape_sequence is None:
        raise ValueError(f"{mission.source}: the mission has no shape_sequence")
    designer = design if design is not None else designed_gains
    designs = []
    for s, stage in enumerate(mission.shape_sequence.stages):
        try:
            designs.append(designer(stage_mission(mission, s), cache_dir))
        except GainDesignError as err:
            key = "formation" if s == 0 else f"shape_sequence.stages[{s - 1}]"
            raise MissionError(
                f"{mission.source}: {key} ({stage.name!r}): no gains can be designed: {err}"
            ) from err
    return tuple(designs)


def sequence_law(mission: Mission, designs: tuple[GainDesign, ...]) -> SequenceLaw:
    """The vectorised law of the mission's sequence with each stage's designed gains."""
    if mission.shape_sequence is None:
        raise ValueError(f"{mission.source}: the mission has no shape_sequence")
    laws = tuple(formation_law(stage_mission(mission, s), d) for s, d in enumerate(designs))
    return SequenceLaw(laws, mission.shape_sequence)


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

"""Designed gains on disk, keyed by the hash of what the design depends on.

A mission is designed once: the gains are written as a gain file
(:mod:`guidance.gain_file`) named by the mission and its design hash, and
re-verified with numpy whenever they are read back.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from guidance.errors import GainDesignError, MissionError
from guidance.gain_file import gains_path, load_design, save_design
from guidance.gain_record import GainDesign, MethodChoice
from guidance.mission import Mission, stage_mission

logger = logging.getLogger(__name__)


def designed_gains(
    mission: Mission, cache_dir: Path, redesign: bool = False, method: MethodChoice = "auto"
) -> GainDesign:
    """The mission's gains from the cache, or designed now and cached.

    With ``method`` exact or fast, cached gains of the other method are designed again.
    A mission with ``guidance.member_loss`` also gets the designs without each single agent
    (:func:`guidance.member_loss.design_reduced`), added to the cached file if it lacks them.
    """
    path = gains_path(mission, cache_dir)
    if path.exists() and not redesign:
        try:
            design = load_design(mission, path)
            if method in ("auto", design.method):
                logger.info("gains for %s read from %s", mission.name, path)
                if mission.member_loss is not None and not design.reduced:
                    design = _with_reduced(mission, design, method)
                    save_design(mission, design, path)
                    logger.info("designs without each agent added to %s", path)
                return design
            logger.info("cached gains are %s, %s asked for: designing again", design.method, method)
        except GainDesignError as err:
            logger.warning("%s; designing again", err)
    # Imported here, not at the top: a companion computer flies cached or exported gains
    # without the SDP solver (cvxpy) installed; only designing needs it.
    try:
        from guidance import gain_design
    except ImportError as err:
        raise GainDesignError(
            f"no gains for mission {mission.name!r} in {cache_dir} and the gain design "
            f"cannot run here ({err}): install the design extra "
            "(pip install 'formation-guidance[sim]'), or design elsewhere with "
            "`formation design MISSION --export gains.json` and fly with --gains gains.json"
        ) from err
    chosen = gain_design.design_method(method, mission.agent_count)
    logger.info(
        "designing gains for %s (%d agents, %s method)", mission.name, mission.agent_count, chosen
    )
    design = gain_design.design_gains(
        mission.formation,
        mission.graph,
        norm_bound=mission.norm_bound,
        form=mission.design_form,
        method=chosen,
    )
    if mission.member_loss is not None:
        design = _with_reduced(mission, design, method)
    save_design(mission, design, path)
    logger.info("gains for %s written to %s", mission.name, path)
    return design


def stage_designs(
    mission: Mission, cache_dir: Path, design: Callable[[Mission, Path], GainDesign] | None = None
) -> tuple[GainDesign, ...]:
    """The verified gains of every stage of the mission's shape_sequence (stage 0: the
    mission's own formation), from the cache or designed now, each keyed by its own design
    hash; MissionError naming the file, the key and the stage when one cannot be designed.
    ``design`` replaces designed_gains (tests)."""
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


def _with_reduced(mission: Mission, design: GainDesign, method: MethodChoice) -> GainDesign:
    """``design`` with the designs of the formation without each single agent."""
    from guidance.member_loss import design_reduced

    logger.info("designing %s without each of its %d agents", mission.name, mission.agent_count)
    reduced = design_reduced(
        mission.formation,
        mission.graph,
        norm_bound=mission.norm_bound,
        form=mission.design_form,
        method=method,
    )
    return replace(design, reduced=reduced)

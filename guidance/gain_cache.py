"""Designed gains on disk, keyed by the hash of what the design depends on.

A mission is designed once: the gains are written as JSON (readable, and easy
to load on a companion computer) named by the mission and its design hash,
and re-verified with numpy whenever they are read back.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from guidance.errors import GainDesignError
from guidance.gain_design import (
    GainDesign,
    MethodChoice,
    design_gains,
    design_method,
    verify_gains,
)
from guidance.gains import EdgeGains
from guidance.mission import Mission

logger = logging.getLogger(__name__)

# Format 1 files written before the fast method came have no "method" and were
# all designed by the exact SDP; the field was added without a format change
# (readers of format 1 ignore keys they do not know).
CACHE_FORMAT = 1


def gains_path(mission: Mission, cache_dir: Path) -> Path:
    """Where the gains of ``mission`` are kept: <cache_dir>/<name>-<hash12>.json."""
    return cache_dir / f"{mission.name}-{mission.design_hash()[:12]}.json"


def save_design(mission: Mission, design: GainDesign, path: Path) -> None:
    """Write ``design`` as JSON at ``path`` (directories are created)."""
    payload = {
        "format": CACHE_FORMAT,
        "mission": mission.name,
        "design_hash": mission.design_hash(),
        "edges": [list(e) for e in mission.graph.edges],
        "a_per_s": design.gains.a.tolist(),
        "b_per_s": design.gains.b.tolist(),
        "gamma_per_s": design.gamma,
        "eigenvalues_per_s": design.eigenvalues.tolist(),
        "form": design.form,
        "solver": design.solver,
        "status": design.status,
        "solve_time_s": design.solve_time_s,
        "norm_bound_per_s": design.norm_bound,
        "method": design.method,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def load_design(mission: Mission, path: Path) -> GainDesign:
    """Read gains written by save_design, check they belong to ``mission`` and re-verify them."""
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise GainDesignError(f"{path}: cannot read the gains: {err}") from err
    if payload.get("format") != CACHE_FORMAT or payload.get("design_hash") != mission.design_hash():
        raise GainDesignError(f"{path}: gains were designed for another mission or format")
    try:
        gains = EdgeGains(
            mission.graph,
            np.asarray(payload["a_per_s"], dtype=float),
            np.asarray(payload["b_per_s"], dtype=float),
        )
        tolerance = 1e-5 * float(payload["norm_bound_per_s"])
        eigenvalues = verify_gains(mission.formation, gains, tolerance)
        method = payload.get("method", "exact")
        if method not in ("exact", "fast"):
            raise ValueError(f"unknown design method {method!r}")
        return GainDesign(
            gains=gains,
            gamma=float(payload["gamma_per_s"]),
            eigenvalues=eigenvalues,
            form=payload["form"],
            solver=str(payload["solver"]),
            status=str(payload["status"]),
            solve_time_s=float(payload["solve_time_s"]),
            norm_bound=float(payload["norm_bound_per_s"]),
            method=method,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise GainDesignError(f"{path}: malformed gains file: {err}") from err


def designed_gains(
    mission: Mission, cache_dir: Path, redesign: bool = False, method: MethodChoice = "auto"
) -> GainDesign:
    """The mission's gains from the cache, or designed now and cached.

    With ``method`` exact or fast, cached gains of the other method are designed again.
    """
    path = gains_path(mission, cache_dir)
    if path.exists() and not redesign:
        try:
            design = load_design(mission, path)
            if method in ("auto", design.method):
                logger.info("gains for %s read from %s", mission.name, path)
                return design
            logger.info("cached gains are %s, %s asked for: designing again", design.method, method)
        except GainDesignError as err:
            logger.warning("%s; designing again", err)
    chosen = design_method(method, mission.agent_count)
    logger.info(
        "designing gains for %s (%d agents, %s method)", mission.name, mission.agent_count, chosen
    )
    design = design_gains(
        mission.formation,
        mission.graph,
        norm_bound=mission.norm_bound,
        form=mission.design_form,
        method=chosen,
    )
    save_design(mission, design, path)
    logger.info("gains for %s written to %s", mission.name, path)
    return design

"""Gain files: designed gains as JSON, tied to the mission by its design hash.

The same format serves the design cache (``.formation-cache/gains/<name>-<hash12>.json``)
and the file that ``formation design --export`` writes for a companion computer. Reading
one back checks that it was designed for this mission (the hash of formation, graph,
bound and form) and verifies the gains again with numpy (Theorem 1's conditions), so a
file that was edited, truncated or meant for another mission is never flown. Nothing here
needs the SDP solver.

With member loss (``guidance.member_loss``) the file also holds, under ``reduced``, the
design of the formation without each single agent, keyed by the removed agent: its gains,
or ``breaks`` with the reason the loss cannot be flown. They are verified on reading too.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from guidance.errors import GainDesignError
from guidance.formation import Formation
from guidance.gain_record import (
    DESIGN_FORMS,
    DESIGN_METHODS,
    GainDesign,
    ReducedDesign,
    verify_gains,
)
from guidance.gains import EdgeGains
from guidance.graph import SensingGraph
from guidance.member_loss import reduced_problem
from guidance.mission import Mission

GAIN_FILE_FORMAT = 1


def gains_path(mission: Mission, cache_dir: Path) -> Path:
    """Where the cache keeps the gains of ``mission``: <cache_dir>/<name>-<hash12>.json."""
    return cache_dir / f"{mission.name}-{mission.design_hash()[:12]}.json"


def save_design(mission: Mission, design: GainDesign, path: Path) -> None:
    """Write ``design`` as JSON at ``path`` (directories are created; the write is atomic)."""
    payload = {
        "format": GAIN_FILE_FORMAT,
        "mission": mission.name,
        "design_hash": mission.design_hash(),
        "agents": mission.agent_count,
        "edges": [list(e) for e in mission.graph.edges],
        **_design_payload(design),
    }
    if design.reduced:
        payload["reduced"] = {
            str(r.removed): {"breaks": r.breaks}
            if r.design is None
            else {
                "edges": [list(e) for e in r.design.gains.graph.edges],
                **_design_payload(r.design),
            }
            for r in design.reduced
        }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def _design_payload(design: GainDesign) -> dict[str, Any]:
    return {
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
        "verification": {
            "passed": True,
            "conditions": "A symmetric; exactly 4 zero eigenvalues spanning range(N); "
            "every other eigenvalue <= -gamma",
        },
    }


def load_design(mission: Mission, path: Path) -> GainDesign:
    """Read a gain file, check it belongs to ``mission`` and verify the gains again.

    Raises GainDesignError naming the file and, for a file of another mission, both
    design hashes.
    """
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise GainDesignError(f"{path}: cannot read the gains: {err}") from err
    if not isinstance(payload, dict):
        raise GainDesignError(f"{path}: not a gain file (expected a JSON object)")
    if payload.get("format") != GAIN_FILE_FORMAT:
        raise GainDesignError(
            f"{path}: gain file format {payload.get('format')!r}, expected {GAIN_FILE_FORMAT}"
        )
    expected = mission.design_hash()
    if payload.get("design_hash") != expected:
        raise GainDesignError(
            f"{path}: designed for design hash {payload.get('design_hash')!r} "
            f"(mission {payload.get('mission')!r}), but mission {mission.name!r} has design "
            f"hash {expected!r}: its formation, graph, norm bound or form differ; "
            "design again with `formation design MISSION --export FILE`"
        )
    try:
        design = _read_design(payload, mission.formation, mission.graph)
        reduced = _read_reduced(payload.get("reduced"), mission)
    except GainDesignError as err:
        raise GainDesignError(f"{path}: {err}") from err
    except (KeyError, TypeError, ValueError) as err:
        raise GainDesignError(f"{path}: malformed gain file: {err}") from err
    return replace(design, reduced=reduced)


def _read_reduced(raw: Any, mission: Mission) -> tuple[ReducedDesign, ...]:
    """The ``reduced`` section: one entry per agent, each verified on its reduced graph."""
    if raw is None:
        return ()
    if not isinstance(raw, dict):
        raise ValueError(f"reduced: expected an object keyed by agent, got {type(raw).__name__}")
    n = mission.agent_count
    if sorted(raw) != sorted(str(k) for k in range(n)):
        raise ValueError(f"reduced: expected one entry per agent 0..{n - 1}, got {sorted(raw)}")
    out = []
    for removed in range(n):
        entry = raw[str(removed)]
        formation, graph, kept = reduced_problem(mission.formation, mission.graph, removed)
        if "breaks" in entry:
            out.append(ReducedDesign(removed, kept, None, str(entry["breaks"])))
            continue
        if [list(e) for e in graph.edges] != entry["edges"]:
            raise ValueError(f"reduced[{removed}]: edges do not match the graph without it")
        try:
            design = _read_design(entry, formation, graph)
        except GainDesignError as err:
            raise GainDesignError(f"gains without agent {removed}: {err}") from err
        out.append(ReducedDesign(removed, kept, design))
    return tuple(out)


def _read_design(payload: dict[str, Any], formation: Formation, graph: SensingGraph) -> GainDesign:
    """One design of a gain file, verified for ``formation`` on ``graph``."""
    gains = EdgeGains(
        graph,
        np.asarray(payload["a_per_s"], dtype=float),
        np.asarray(payload["b_per_s"], dtype=float),
    )
    norm_bound = float(payload["norm_bound_per_s"])
    form = payload["form"]
    if form not in DESIGN_FORMS:
        raise ValueError(f"form {form!r} is not one of {DESIGN_FORMS}")
    eigenvalues = verify_gains(formation, gains, 1e-5 * norm_bound, norm_bound=norm_bound)
    # Files written before the fast method existed have no method: they were exact.
    method = payload.get("method", "exact")
    if method not in DESIGN_METHODS:
        raise ValueError(f"method {method!r} is not one of {DESIGN_METHODS}")
    return GainDesign(
        gains=gains,
        gamma=float(payload["gamma_per_s"]),
        eigenvalues=eigenvalues,
        form=form,
        solver=str(payload["solver"]),
        status=str(payload["status"]),
        solve_time_s=float(payload["solve_time_s"]),
        norm_bound=norm_bound,
        method=method,
    )

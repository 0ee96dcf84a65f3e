"""Run directories: runs/<mission>-<time>/ with metrics.json and figures."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

GAINS_FILE_NAME = "gains.json"
"""A run directory's copy of the gains flown (``formation replay``'s default gains, so that a
replay does not depend on designing them again bit for bit)."""


def new_run_directory(root: Path, mission_name: str) -> Path:
    """Create and return runs/<mission>-<YYYYmmdd-HHMMSS>[-k]/ under ``root``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = root / f"{mission_name}-{stamp}"
    path = base
    k = 1
    while path.exists():
        path = base.with_name(f"{base.name}-{k}")
        k += 1
    path.mkdir(parents=True)
    return path


def write_metrics(path: Path, metrics: dict[str, Any]) -> Path:
    """Write ``metrics`` as metrics.json in ``path``."""
    target = path / "metrics.json"
    target.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return target

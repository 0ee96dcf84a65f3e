"""Autopilot gains per aircraft model, read from the model's envelope file.

An envelope file may hold an ``autopilot_gains`` mapping of
:class:`~fdm.autopilot.AutopilotGains` field names to numbers; fields left
out keep their defaults (tuned on the J3Cub, whose file has no such section).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from fdm.autopilot import AutopilotGains
from fdm.envelope import GAINS_KEY, find_model_file, read_model_file
from fdm.errors import ConfigError


def gains_from_mapping(data: Any, source: str) -> AutopilotGains:
    """Build gains from a mapping; unknown keys and non-finite numbers are rejected."""
    if data is None:
        return AutopilotGains()
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {GAINS_KEY} must be a mapping, got {type(data).__name__}")
    allowed = {f.name for f in dataclasses.fields(AutopilotGains)}
    kwargs: dict[str, float] = {}
    for key, value in data.items():
        if key not in allowed:
            raise ConfigError(
                f"{source}: unknown key {GAINS_KEY}.{key} (allowed: {sorted(allowed)})"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: {GAINS_KEY}.{key} must be a number, got {value!r}")
        if not math.isfinite(value) or value < 0.0:
            raise ConfigError(f"{source}: {GAINS_KEY}.{key} must be finite and >= 0, got {value}")
        kwargs[key] = float(value)
    return AutopilotGains(**kwargs)


def load_gains(model: str, search_dirs: tuple[Path, ...] = ()) -> AutopilotGains:
    """Gains of ``model`` from its envelope file (defaults where the file gives none)."""
    path = find_model_file(model, search_dirs)
    return gains_from_mapping(read_model_file(path).get(GAINS_KEY), str(path))

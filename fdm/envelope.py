"""Flight envelope of an aircraft, kept as data next to the model.

One YAML file per model in ``fdm/envelopes/<model>.yaml`` (or in a custom
models folder, next to the model's own folder as ``<model>.yaml``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from fdm.errors import ConfigError, ModelNotFoundError
from fdm.units import deg_to_rad
from guidance.frames import STANDARD_GRAVITY_M_S2

_log = logging.getLogger(__name__)

ENVELOPES_DIR = Path(__file__).resolve().parent / "envelopes"
"""Folder of the envelope files shipped with :mod:`fdm`."""


@dataclass(frozen=True)
class Envelope:
    """Speed, turn-rate and attitude limits the guidance and autopilot respect."""

    model: str
    """JSBSim model name the envelope belongs to."""
    v_min_m_s: float
    """Lowest commandable true airspeed, m/s."""
    v_max_m_s: float
    """Highest commandable true airspeed, m/s."""
    omega_max_rad_s: float
    """Largest commandable |heading rate|, rad/s (see :meth:`omega_max_at_rad_s`)."""
    bank_limit_rad: float
    """Largest |bank angle| the autopilot commands, rad."""
    bank_rate_limit_rad_s: float
    """Largest rate of change of the commanded bank angle, rad/s."""
    climb_rate_limit_m_s: float
    """Largest |climb rate| the altitude loop commands, m/s."""
    acceleration_limit_m_s2: float
    """Ramp rate of the airspeed command inside the autopilot, m/s^2."""

    def __post_init__(self) -> None:
        for field in fields(self):
            if field.name == "model":
                continue
            value = getattr(self, field.name)
            if not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"Envelope.{field.name} must be finite and > 0, got {value!r}")
        if self.v_min_m_s >= self.v_max_m_s:
            raise ConfigError(
                f"Envelope v_min_m_s ({self.v_min_m_s}) must be below v_max_m_s ({self.v_max_m_s})"
            )
        if self.bank_limit_rad >= math.pi / 2:
            raise ConfigError(f"Envelope bank_limit_rad must be < pi/2, got {self.bank_limit_rad}")

    def omega_max_at_rad_s(self, airspeed_m_s: float) -> float:
        """Largest |heading rate| at this airspeed, rad/s.

        The smaller of ``omega_max_rad_s`` and the coordinated-turn rate at
        the bank limit, ``g tan(bank_limit) / v``.
        """
        v = max(airspeed_m_s, 1e-3)
        return min(self.omega_max_rad_s, STANDARD_GRAVITY_M_S2 * math.tan(self.bank_limit_rad) / v)


GAINS_KEY = "autopilot_gains"
"""Optional section of an envelope file: autopilot gains (see :func:`fdm.gains.load_gains`)."""

_KEYS_DEG = {"bank_limit_deg": "bank_limit_rad", "bank_rate_limit_deg_s": "bank_rate_limit_rad_s"}


def envelope_from_mapping(data: dict[str, Any], source: str) -> Envelope:
    """Build an :class:`Envelope` from a YAML mapping; unknown keys are rejected.

    Degrees are accepted for ``bank_limit_deg`` and ``bank_rate_limit_deg_s``
    (or radians under the ``_rad`` names).  The :data:`GAINS_KEY` section is
    left to :func:`fdm.gains.load_gains`.  ``source`` names the file in errors.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping at top level, got {type(data).__name__}")
    allowed = {f.name for f in fields(Envelope)} | set(_KEYS_DEG)
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == GAINS_KEY:
            continue
        if key not in allowed:
            raise ConfigError(f"{source}: unknown key {key!r} (allowed: {sorted(allowed)})")
        if key == "model":
            kwargs[key] = str(value)
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: key {key!r} must be a number, got {value!r}")
        if key in _KEYS_DEG:
            kwargs[_KEYS_DEG[key]] = deg_to_rad(float(value))
        else:
            kwargs[key] = float(value)
    missing = {f.name for f in fields(Envelope)} - set(kwargs)
    if missing:
        raise ConfigError(f"{source}: missing keys {sorted(missing)}")
    try:
        return Envelope(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def find_model_file(model: str, search_dirs: tuple[Path, ...] = ()) -> Path:
    """Path of ``<model>.yaml`` in ``search_dirs`` (first) or :data:`ENVELOPES_DIR`.

    Raises :class:`~fdm.errors.ModelNotFoundError` naming the model and the
    places searched when there is none.
    """
    candidates = [Path(d) / f"{model}.yaml" for d in search_dirs]
    candidates.append(ENVELOPES_DIR / f"{model}.yaml")
    for path in candidates:
        if path.is_file():
            return path
    raise ModelNotFoundError(
        f"no envelope file for aircraft model {model!r}; looked for "
        + ", ".join(str(c) for c in candidates)
    )


def read_model_file(path: Path) -> dict[str, Any]:
    """The YAML mapping in ``path`` (``yaml.safe_load``); errors name the file."""
    with path.open(encoding="utf-8") as stream:
        try:
            data = yaml.safe_load(stream)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at top level, got {type(data).__name__}")
    return data


def load_envelope(model: str, search_dirs: tuple[Path, ...] = ()) -> Envelope:
    """Load the envelope of ``model`` from its file (see :func:`find_model_file`)."""
    path = find_model_file(model, search_dirs)
    envelope = envelope_from_mapping(read_model_file(path), str(path))
    if envelope.model != model:
        raise ConfigError(f"{path}: key 'model' is {envelope.model!r}, expected {model!r}")
    _log.debug("loaded envelope for %s from %s", model, path)
    return envelope

"""Flight dynamics: JSBSim fixed-wing aircraft with a low-level autopilot.

Knows nothing of MAVLink or of the guidance.  SI units and radians at every
public boundary; the world frame is NED (north, east, down) with geodetic
latitude and longitude in radians, altitude above mean sea level in metres
and compass headings (NED yaw, clockwise from true north).

The entry points::

    from fdm import Fleet, Pose, AutopilotCommand, WindConfig
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from fdm.autopilot import Autopilot, AutopilotCommand, AutopilotGains
from fdm.config import WindConfig
from fdm.envelope import Envelope, load_envelope
from fdm.errors import (
    ConfigError,
    FdmError,
    ModelLoadError,
    ModelNotFoundError,
    PropertyMissingError,
    SimulationDivergedError,
    TrimError,
)
from fdm.gains import load_gains
from fdm.trim_data import TrimPoint, TrimTable

if TYPE_CHECKING:
    from fdm.aircraft import Aircraft, AircraftState, Pose, trim_table
    from fdm.fleet import Fleet, FleetState

_NEEDS_JSBSIM = {
    "Aircraft": "fdm.aircraft",
    "AircraftState": "fdm.aircraft",
    "Pose": "fdm.aircraft",
    "trim_table": "fdm.aircraft",
    "Fleet": "fdm.fleet",
    "FleetState": "fdm.fleet",
}
"""Names imported on first use, so that the envelope and the autopilot's settings load on a
companion computer without JSBSim (mavlink_bridge.companion reads the envelope)."""


def __getattr__(name: str) -> Any:
    module = _NEEDS_JSBSIM.get(name)
    if module is None:
        raise AttributeError(f"module 'fdm' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "Aircraft",
    "AircraftState",
    "Autopilot",
    "AutopilotCommand",
    "AutopilotGains",
    "ConfigError",
    "Envelope",
    "FdmError",
    "Fleet",
    "FleetState",
    "ModelLoadError",
    "ModelNotFoundError",
    "Pose",
    "PropertyMissingError",
    "SimulationDivergedError",
    "TrimError",
    "TrimPoint",
    "TrimTable",
    "WindConfig",
    "load_envelope",
    "load_gains",
    "trim_table",
]

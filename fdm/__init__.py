"""Flight dynamics: JSBSim fixed-wing aircraft with a low-level autopilot.

Knows nothing of MAVLink or of the guidance.  SI units and radians at every
public boundary; the world frame is NED (north, east, down) with geodetic
latitude and longitude in radians, altitude above mean sea level in metres
and compass headings (NED yaw, clockwise from true north).

The entry points::

    from fdm import Fleet, Pose, AutopilotCommand, WindConfig
"""

from fdm.aircraft import Aircraft, AircraftState, Pose, TrimPoint, TrimTable, trim_table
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
from fdm.fleet import Fleet, FleetState
from fdm.gains import load_gains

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

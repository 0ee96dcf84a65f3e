"""The exceptions raised by :mod:`fdm`, subclassing builtins."""

from __future__ import annotations


class FdmError(Exception):
    """Base class of every error raised on purpose by :mod:`fdm`."""


class ModelNotFoundError(FdmError, FileNotFoundError):
    """An aircraft model name was not found in the folders searched."""


class ModelLoadError(FdmError, RuntimeError):
    """JSBSim found the model file but failed to load it."""


class PropertyMissingError(FdmError, KeyError):
    """A property that :mod:`fdm` relies on does not exist on the loaded model."""


class TrimError(FdmError, RuntimeError):
    """Trim for level flight failed.

    The message names the aircraft, the airspeed and the altitude.
    """

    def __init__(self, model: str, airspeed_m_s: float, altitude_msl_m: float, reason: str):
        self.model = model
        self.airspeed_m_s = airspeed_m_s
        self.altitude_msl_m = altitude_msl_m
        self.reason = reason
        super().__init__(
            f"trim for level flight failed for aircraft {model!r} at airspeed "
            f"{airspeed_m_s:.2f} m/s and altitude {altitude_msl_m:.1f} m MSL: {reason}"
        )


class ConfigError(FdmError, ValueError):
    """A configuration value or file is invalid (names the file and key)."""


class SimulationDivergedError(FdmError, RuntimeError):
    """An aircraft's state became non-finite (NaN or infinite)."""

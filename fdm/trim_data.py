"""Level-flight trim data, free of JSBSim (so the autopilot can use it sans-I/O)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class TrimPoint:
    """Controls and attitude of steady level flight at one airspeed."""

    airspeed_m_s: float
    """True airspeed, m/s."""
    altitude_msl_m: float
    """Altitude of the trim, m MSL."""
    throttle: float
    """Throttle, 0..1."""
    elevator: float
    """Total elevator command (command plus pitch trim), -1..1, + nose down."""
    aileron: float
    """Aileron command, -1..1, + rolls right."""
    rudder: float
    """Rudder command, -1..1, + yaws nose left."""
    pitch_rad: float
    """Pitch attitude, rad."""


@dataclass(frozen=True)
class TrimTable:
    """Level-flight trim against airspeed, for feed-forward in the autopilot.

    Every array has shape ``(k,)``, airspeeds strictly increasing.
    """

    model: str
    """JSBSim model name."""
    altitude_msl_m: float
    """Altitude the table was trimmed at, m MSL."""
    airspeed_m_s: npt.NDArray[np.float64]
    """True airspeeds, m/s, shape (k,)."""
    throttle: npt.NDArray[np.float64]
    """Throttle at each airspeed, 0..1, shape (k,)."""
    elevator: npt.NDArray[np.float64]
    """Total elevator at each airspeed, -1..1, shape (k,)."""
    pitch_rad: npt.NDArray[np.float64]
    """Pitch attitude at each airspeed, rad, shape (k,)."""

    def __post_init__(self) -> None:
        names = ("airspeed_m_s", "throttle", "elevator", "pitch_rad")
        arrays = [np.array(getattr(self, name), dtype=np.float64) for name in names]
        k = arrays[0].shape
        for name, array in zip(names, arrays, strict=True):
            if array.ndim != 1 or array.shape != k or array.shape[0] < 2:
                raise ValueError(
                    f"TrimTable.{name}: expected shape ({k[0] if k else 'k'},) with k >= 2, "
                    f"got {array.shape}"
                )
            if not np.all(np.isfinite(array)):
                raise ValueError(f"TrimTable.{name} must be finite")
            # shared through caches: make the copy read-only
            array.flags.writeable = False
            object.__setattr__(self, name, array)
        if not np.all(np.diff(arrays[0]) > 0.0):
            raise ValueError("TrimTable.airspeed_m_s must be strictly increasing")

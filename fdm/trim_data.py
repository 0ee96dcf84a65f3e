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

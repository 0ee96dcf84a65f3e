"""Configuration of the simulated atmosphere, as frozen dataclasses.

Kept flat and SI-suffixed so that the mission loader can build them from its
own dataclasses field by field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Protocol

from fdm.errors import ConfigError


class _TurbulenceLike(Protocol):
    @property
    def severity(self) -> int: ...
    @property
    def windspeed_20ft_m_s(self) -> float: ...


class MissionWindLike(Protocol):
    """The shape of ``guidance.mission.WindConfig`` (duck-typed: fdm imports no guidance)."""

    @property
    def north_m_s(self) -> float: ...
    @property
    def east_m_s(self) -> float: ...
    @property
    def down_m_s(self) -> float: ...
    @property
    def turbulence(self) -> _TurbulenceLike | None: ...


@dataclass(frozen=True)
class WindConfig:
    """Steady wind and Dryden (MIL-F-8785C) turbulence for one aircraft or a fleet.

    The steady wind is the velocity of the air mass in the local NED frame (the
    direction the air moves *to*, not the meteorological "from" direction).
    """

    wind_north_m_s: float = 0.0
    """North component of the steady wind, m/s (air moving north is positive)."""
    wind_east_m_s: float = 0.0
    """East component of the steady wind, m/s."""
    wind_down_m_s: float = 0.0
    """Down component of the steady wind, m/s (positive is a downdraught)."""
    turbulence_severity: int = 0
    """JSBSim milspec severity index: 0 none, 1 light (1e-2 exceedance), 3
    moderate (1e-3), 4 severe (1e-5), up to 7; see MIL-HDBK-1797 figure 266."""
    turbulence_windspeed_20ft_m_s: float = 0.0
    """Mean wind speed 20 ft above ground that scales low-altitude turbulence, m/s."""

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if not math.isfinite(float(value)):
                raise ConfigError(f"WindConfig.{field.name} must be finite, got {value!r}")
        if isinstance(self.turbulence_severity, bool) or not isinstance(
            self.turbulence_severity, int
        ):
            raise ConfigError(
                "WindConfig.turbulence_severity must be an int in 0..7, "
                f"got {self.turbulence_severity!r}"
            )
        if not 0 <= self.turbulence_severity <= 7:
            raise ConfigError(
                f"WindConfig.turbulence_severity must be in 0..7, got {self.turbulence_severity}"
            )
        if self.turbulence_windspeed_20ft_m_s < 0.0:
            raise ConfigError(
                "WindConfig.turbulence_windspeed_20ft_m_s must be >= 0, "
                f"got {self.turbulence_windspeed_20ft_m_s}"
            )

    @classmethod
    def from_mission(cls, wind: MissionWindLike | None) -> WindConfig:
        """Build from a mission's wind section (``None``: calm air)."""
        if wind is None:
            return cls()
        turbulence = wind.turbulence
        return cls(
            wind_north_m_s=float(wind.north_m_s),
            wind_east_m_s=float(wind.east_m_s),
            wind_down_m_s=float(wind.down_m_s),
            turbulence_severity=0 if turbulence is None else int(turbulence.severity),
            turbulence_windspeed_20ft_m_s=(
                0.0 if turbulence is None else float(turbulence.windspeed_20ft_m_s)
            ),
        )

    @property
    def has_turbulence(self) -> bool:
        """True when the turbulence model is to be switched on."""
        return self.turbulence_severity > 0 or self.turbulence_windspeed_20ft_m_s > 0.0


CALM = WindConfig()
"""No wind, no turbulence."""

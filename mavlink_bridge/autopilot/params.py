"""The endpoint's own parameters, validated on PARAM_SET.

Names follow ArduPlane where it has one (AIRSPEED_MIN, AIRSPEED_MAX, AIRSPEED_CRUISE,
ROLL_LIMIT_DEG, SYSID_THISMAV, ADSB_LIST_RADIUS, ADSB_LIST_MAX, WP_LOITER_RAD); the per-target
ADS-B rate has no ArduPilot equivalent and is called ADSB_RATE_HZ.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.errors import MavlinkBridgeError

logger = logging.getLogger(__name__)


class ParameterError(MavlinkBridgeError, ValueError):
    """A parameter name is unknown or a value is refused."""


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its range, type and whether PARAM_SET may change it."""

    name: str
    default: float
    min_value: float
    max_value: float
    param_type: int
    """MAV_PARAM_TYPE of the value on the wire."""
    writable: bool = True
    integer: bool = False


class ParameterTable:
    """Ordered parameter values with per-parameter ranges and cross checks."""

    def __init__(self, specs: list[ParameterSpec]) -> None:
        self._specs = {spec.name: spec for spec in specs}
        self._order = [spec.name for spec in specs]
        self._values = {spec.name: spec.default for spec in specs}
        for spec in specs:
            self._check_range(spec, spec.default)
        self._check_consistent(self._values)

    def __len__(self) -> int:
        return len(self._order)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def names(self) -> list[str]:
        """Parameter names in index order."""
        return list(self._order)

    def index(self, name: str) -> int:
        """Index of a parameter (raises ParameterError when unknown)."""
        if name not in self._specs:
            raise ParameterError(f"unknown parameter {name!r}")
        return self._order.index(name)

    def spec(self, name: str) -> ParameterSpec:
        """Spec of a parameter (raises ParameterError when unknown)."""
        if name not in self._specs:
            raise ParameterError(f"unknown parameter {name!r}")
        return self._specs[name]

    def set(self, name: str, value: float) -> float:
        """Validate and set a value; returns the stored value or raises ParameterError."""
        spec = self.spec(name)
        if not spec.writable:
            raise ParameterError(f"{name} is read-only")
        if not math.isfinite(value):
            raise ParameterError(f"{name}: non-finite value {value}")
        if spec.integer:
            if value != round(value):
                raise ParameterError(f"{name}: must be an integer, got {value}")
            value = float(round(value))
        self._check_range(spec, value)
        candidate = dict(self._values)
        candidate[name] = value
        self._check_consistent(candidate)
        self._values[name] = value
        return value

    @staticmethod
    def _check_range(spec: ParameterSpec, value: float) -> None:
        if not spec.min_value <= value <= spec.max_value:
            raise ParameterError(
                f"{spec.name}: {value} outside [{spec.min_value}, {spec.max_value}]"
            )

    @staticmethod
    def _check_consistent(values: dict[str, float]) -> None:
        lo, hi = values.get("AIRSPEED_MIN"), values.get("AIRSPEED_MAX")
        if lo is not None and hi is not None and lo >= hi:
            raise ParameterError(f"AIRSPEED_MIN ({lo}) must be below AIRSPEED_MAX ({hi})")
        cruise = values.get("AIRSPEED_CRUISE")
        if lo is not None and hi is not None and cruise is not None and not lo <= cruise <= hi:
            raise ParameterError(
                f"AIRSPEED_CRUISE ({cruise}) must lie in AIRSPEED_MIN..AIRSPEED_MAX ({lo}..{hi})"
            )


def plane_parameters(
    system_id: int,
    v_min_m_s: float,
    v_max_m_s: float,
    cruise_m_s: float,
    bank_limit_rad: float,
    adsb_radius_m: float,
    adsb_rate_hz: float,
    loiter_radius_m: float,
) -> ParameterTable:
    """The parameter set of one endpoint; airspeed limits may not leave the airframe's."""
    real = mavlink.MAV_PARAM_TYPE_REAL32
    int8, int16 = mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16
    bank_limit_deg = round(math.degrees(bank_limit_rad), 3)
    # ArduPilot stores the airspeed limits as whole m/s; keep them inside the airframe's.
    v_lo, v_hi = float(math.ceil(v_min_m_s)), float(math.floor(v_max_m_s))
    return ParameterTable(
        [
            ParameterSpec("AIRSPEED_MIN", v_lo, v_lo, v_hi, int16, True, True),
            ParameterSpec("AIRSPEED_MAX", v_hi, v_lo, v_hi, int16, True, True),
            ParameterSpec("AIRSPEED_CRUISE", cruise_m_s, v_lo, v_hi, real),
            ParameterSpec(
                "ROLL_LIMIT_DEG", round(bank_limit_deg, 3), 1.0, round(bank_limit_deg, 3), real
            ),
            ParameterSpec(
                "SYSID_THISMAV", system_id, 1, 255, mavlink.MAV_PARAM_TYPE_INT16, False, True
            ),
            ParameterSpec("ADSB_LIST_RADIUS", adsb_radius_m, 0.0, 100_000.0, real),
            ParameterSpec("ADSB_LIST_MAX", 25, 1, 100, int8, True, True),
            ParameterSpec("ADSB_RATE_HZ", adsb_rate_hz, 0.1, 50.0, real),
            ParameterSpec(
                "WP_LOITER_RAD",
                loiter_radius_m,
                10.0,
                1000.0,
                mavlink.MAV_PARAM_TYPE_INT16,
                True,
                True,
            ),
        ]
    )

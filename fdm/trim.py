"""Level-flight trim tables: JSBSim's trim, or flown with the autopilot.

JSBSim's own trim (:func:`fdm.aircraft.trim_table`) works on the J3Cub; for
a model where it fails, :func:`flown_trim_table` flies the aircraft under the
autopilot (with a neutral feed-forward) at each speed until it is steady, and
records throttle, elevator and pitch.  :func:`level_trim_table` tries the
first and falls back to the second.  Tables are cached per model, aircraft
folders, altitude (50 m buckets) and speeds, for the life of the process.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fdm.aircraft import (
    Aircraft,
    Col,
    Pose,
    TrimPoint,
    TrimTable,
    autopilot_input,
    raw_to_si,
    trim_table,
)
from fdm.autopilot import Autopilot, AutopilotCommand, AutopilotGains
from fdm.envelope import Envelope
from fdm.errors import TrimError

_log = logging.getLogger(__name__)

_SETTLE_S = 60.0
_AVERAGE_S = 5.0
_RATE_HZ = 30.0
_STEADY_AIRSPEED_M_S = 0.3
_STEADY_CLIMB_M_S = 0.1


def _neutral_table(model: str, altitude_msl_m: float, envelope: Envelope) -> TrimTable:
    speeds = np.array([envelope.v_min_m_s, envelope.v_max_m_s])
    return TrimTable(
        model=model,
        altitude_msl_m=altitude_msl_m,
        airspeed_m_s=speeds,
        throttle=np.full(2, 0.5),
        elevator=np.zeros(2),
        pitch_rad=np.zeros(2),
    )


def fly_to_trim(
    model: str,
    altitude_msl_m: float,
    airspeed_m_s: float,
    envelope: Envelope,
    aircraft_dirs: Sequence[Path] = (),
    gains: AutopilotGains | None = None,
    settle_s: float = _SETTLE_S,
) -> TrimPoint:
    """Fly straight and level at ``airspeed_m_s`` under the autopilot until steady.

    Starts untrimmed (neutral controls, half throttle), flies ``settle_s``
    seconds, and returns the mean controls and pitch over the last 5 s.
    Raises :class:`~fdm.errors.TrimError` when the flight is not steady
    (airspeed off by more than 0.3 m/s or climbing faster than 0.1 m/s).
    The airspeed is not clamped to the envelope here.
    """
    plane = Aircraft(model, aircraft_dirs)
    pose = Pose(0.0, 0.0, altitude_msl_m, 0.0)
    plane.initialise(pose, airspeed_m_s, trim=False)
    wide = Envelope(
        model=envelope.model,
        v_min_m_s=min(envelope.v_min_m_s, airspeed_m_s),
        v_max_m_s=max(envelope.v_max_m_s, airspeed_m_s),
        omega_max_rad_s=envelope.omega_max_rad_s,
        bank_limit_rad=envelope.bank_limit_rad,
        bank_rate_limit_rad_s=envelope.bank_rate_limit_rad_s,
        climb_rate_limit_m_s=envelope.climb_rate_limit_m_s,
        acceleration_limit_m_s2=envelope.acceleration_limit_m_s2,
    )
    autopilot = Autopilot(1, wide, _neutral_table(model, altitude_msl_m, wide), gains, _RATE_HZ)
    autopilot.set_command(
        0, AutopilotCommand(airspeed_m_s, altitude_msl_m, turn_rate_ned_rad_s=0.0)
    )
    autopilot.reset(np.array([airspeed_m_s]), np.array([0.5]), 0.0)
    steps_per_cycle = round(120.0 / _RATE_HZ)
    cycles = round(settle_s * _RATE_HZ)
    averaged = round(_AVERAGE_S * _RATE_HZ)
    log: list[tuple[float, float, float, float, float, float, float]] = []
    for k in range(cycles):
        si = raw_to_si(np.asarray([plane.read_raw()]))
        out = autopilot.update(
            autopilot_input(si),
            k / _RATE_HZ,
        )
        plane.set_controls(
            float(out.aileron[0]),
            float(out.elevator[0]),
            float(out.rudder[0]),
            float(out.throttle[0]),
        )
        plane.run(steps_per_cycle)
        if not np.all(np.isfinite(si)):
            raise TrimError(model, airspeed_m_s, altitude_msl_m, "flown trim diverged")
        if k >= cycles - averaged:
            log.append(
                (
                    float(out.throttle[0]),
                    float(out.elevator[0]),
                    float(out.aileron[0]),
                    float(out.rudder[0]),
                    float(si[0, Col.PITCH_RAD]),
                    float(si[0, Col.AIRSPEED_M_S]),
                    float(si[0, Col.CLIMB_RATE_M_S]),
                )
            )
    mean = np.mean(np.asarray(log), axis=0)
    airspeed_error = abs(mean[5] - airspeed_m_s)
    if airspeed_error > _STEADY_AIRSPEED_M_S or abs(mean[6]) > _STEADY_CLIMB_M_S:
        raise TrimError(
            model,
            airspeed_m_s,
            altitude_msl_m,
            f"flown trim not steady after {settle_s:g} s: airspeed off by "
            f"{airspeed_error:.2f} m/s, climbing {mean[6]:.2f} m/s",
        )
    return TrimPoint(
        airspeed_m_s=airspeed_m_s,
        altitude_msl_m=altitude_msl_m,
        throttle=float(mean[0]),
        elevator=float(mean[1]),
        aileron=float(mean[2]),
        rudder=float(mean[3]),
        pitch_rad=float(mean[4]),
    )


@functools.lru_cache(maxsize=32)
def _flown_cached(
    model: str,
    aircraft_dirs: tuple[Path, ...],
    altitude_msl_m: float,
    speeds: tuple[float, ...],
    envelope: Envelope,
    gains: AutopilotGains | None,
) -> TrimTable:
    rows: list[TrimPoint] = []
    for speed in speeds:
        try:
            rows.append(fly_to_trim(model, altitude_msl_m, speed, envelope, aircraft_dirs, gains))
        except TrimError as exc:
            _log.info("flown trim table for %s: skipping %.1f m/s (%s)", model, speed, exc.reason)
        _log.info("flown trim table for %s: %.1f m/s done", model, speed)
    if len(rows) < 2:
        raise TrimError(model, speeds[0], altitude_msl_m, "fewer than two speeds flown to trim")
    return TrimTable(
        model=model,
        altitude_msl_m=altitude_msl_m,
        airspeed_m_s=np.array([r.airspeed_m_s for r in rows]),
        throttle=np.array([r.throttle for r in rows]),
        elevator=np.array([r.elevator for r in rows]),
        pitch_rad=np.array([r.pitch_rad for r in rows]),
    )


def _speeds_key(speeds_m_s: Sequence[float]) -> tuple[float, ...]:
    speeds = tuple(float(s) for s in speeds_m_s)
    if len(speeds) < 2 or any(b <= a for a, b in itertools.pairwise(speeds)):
        raise ValueError(f"speeds_m_s must be at least two increasing speeds, got {speeds}")
    if not all(math.isfinite(s) and s > 0.0 for s in speeds):
        raise ValueError(f"speeds_m_s must be finite and > 0, got {speeds}")
    return speeds


def flown_trim_table(
    model: str,
    altitude_msl_m: float,
    speeds_m_s: Sequence[float],
    envelope: Envelope,
    aircraft_dirs: Sequence[Path] = (),
    gains: AutopilotGains | None = None,
) -> TrimTable:
    """Trim table flown with the autopilot (about 0.3 s of CPU per speed).

    Speeds that do not settle are left out; fewer than two raise
    :class:`~fdm.errors.TrimError`.  Cached per model, folders, altitude
    (50 m buckets), speeds, envelope and gains.
    """
    altitude_key = 50.0 * round(altitude_msl_m / 50.0)
    return _flown_cached(
        model,
        tuple(Path(d) for d in aircraft_dirs),
        altitude_key,
        _speeds_key(speeds_m_s),
        envelope,
        gains,
    )


def level_trim_table(
    model: str,
    altitude_msl_m: float,
    speeds_m_s: Sequence[float],
    envelope: Envelope,
    aircraft_dirs: Sequence[Path] = (),
    gains: AutopilotGains | None = None,
) -> TrimTable:
    """JSBSim's trim table where it works, else the flown one."""
    try:
        return trim_table(model, altitude_msl_m, speeds_m_s, aircraft_dirs)
    except TrimError as exc:
        _log.warning("JSBSim trim failed for %s (%s); flying a trim table", model, exc.reason)
        return flown_trim_table(model, altitude_msl_m, speeds_m_s, envelope, aircraft_dirs, gains)


def trim_point_at(table: TrimTable, airspeed_m_s: float) -> TrimPoint:
    """Trim at ``airspeed_m_s`` interpolated in ``table`` (ends held outside it)."""

    def at(values: np.ndarray) -> float:
        return float(np.interp(airspeed_m_s, table.airspeed_m_s, values))

    return TrimPoint(
        airspeed_m_s=airspeed_m_s,
        altitude_msl_m=table.altitude_msl_m,
        throttle=at(table.throttle),
        elevator=at(table.elevator),
        aileron=0.0,
        rudder=0.0,
        pitch_rad=at(table.pitch_rad),
    )

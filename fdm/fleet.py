"""Many JSBSim aircraft with their autopilots, stepped together in one process.

The interface a simulator process drives::

    fleet = Fleet.from_poses("J3Cub", poses, airspeed_m_s=30.0, wind=WindConfig(...))
    fleet.set_command(0, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=0.1))
    fleet.step(0.1)            # 12 JSBSim steps of 1/120 s, autopilot at 30 Hz
    s = fleet.state()          # FleetState: numpy arrays, agent axis first

JSBSim steps at 120 Hz; the autopilot runs every ``120 / autopilot_rate_hz``
JSBSim steps, from the aircraft's true states, before the steps it governs.
Time is simulation time only: nothing here reads a clock.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from fdm.aircraft import (
    JSBSIM_RATE_HZ,
    Aircraft,
    Col,
    Pose,
    TrimTable,
    _install_logging_bridge,
    autopilot_input,
    raw_to_si,
    trim_table,
)
from fdm.autopilot import (
    DEFAULT_RATE_HZ,
    Autopilot,
    AutopilotCommand,
    AutopilotGains,
)
from fdm.config import CALM, WindConfig
from fdm.envelope import Envelope, load_envelope
from fdm.errors import SimulationDivergedError, TrimError
from fdm.gains import load_gains
from fdm.trim import flown_trim_table, level_trim_table, trim_point_at

_log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

TrimMethod = Literal["jsbsim", "flown", "auto"]
"""How :meth:`Fleet.from_poses` finds level flight."""

_TRIM_TABLE_MARGIN_M_S = 6.0
_TRIM_TABLE_STEP_M_S = 2.0


@dataclass(frozen=True)
class FleetState:
    """State of ``n`` aircraft at ``time_s``; SI units, NED frame, agent axis first."""

    time_s: float
    """Simulation time, s."""
    latitude_rad: FloatArray
    """Geodetic latitude, rad, shape (n,)."""
    longitude_rad: FloatArray
    """Longitude, rad, shape (n,)."""
    altitude_msl_m: FloatArray
    """Altitude above mean sea level, m, shape (n,)."""
    velocity_ned_m_s: FloatArray
    """Velocity over ground (north, east, down), m/s, shape (n, 3)."""
    attitude_rad: FloatArray
    """Euler angles (roll, pitch, yaw), rad, shape (n, 3); yaw is the compass
    heading (NED yaw) in [0, 2 pi)."""
    body_rates_rad_s: FloatArray
    """Body rates (p, q, r), rad/s, shape (n, 3)."""
    airspeed_m_s: FloatArray
    """True airspeed, m/s, shape (n,)."""
    groundspeed_m_s: FloatArray
    """Horizontal speed over ground, m/s, shape (n,)."""
    climb_rate_m_s: FloatArray
    """Rate of climb, m/s (up positive), shape (n,)."""
    heading_rate_rad_s: FloatArray
    """Rate of the compass heading (Euler yaw rate), rad/s, shape (n,); the
    quantity the turn-rate command controls."""
    course_rad: FloatArray
    """Ground-track angle (course over ground, clockwise from north), rad in
    [0, 2 pi), shape (n,)."""
    course_rate_rad_s: FloatArray
    """Ground-track rate, rad/s, shape (n,): ``heading_rate * (v_g . v_a) /
    |v_g|^2`` with the horizontal ground and air velocities, exact for a
    turn at constant airspeed and sideslip in a steady wind (equal to the
    heading rate in calm air)."""
    throttle: FloatArray
    """Throttle position, 0..1, shape (n,)."""
    wind_ned_m_s: FloatArray
    """Total wind (steady plus turbulence) at each aircraft, (north, east,
    down) m/s, shape (n, 3)."""
    command_airspeed_m_s: FloatArray
    """Commanded true airspeed in force, m/s, shape (n,)."""
    command_altitude_msl_m: FloatArray
    """Commanded altitude in force, m MSL, shape (n,)."""
    command_turn_rate_rad_s: FloatArray
    """Commanded heading rate, rad/s, shape (n,); NaN where a bank is commanded."""
    command_bank_rad: FloatArray
    """Commanded bank, rad, shape (n,); NaN where a turn rate is commanded."""
    bank_reference_rad: FloatArray
    """The autopilot's rate-limited bank reference, rad, shape (n,)."""

    @property
    def n(self) -> int:
        """Number of aircraft."""
        return int(self.latitude_rad.shape[0])

    @property
    def turn_rate_ned_rad_s(self) -> FloatArray:
        """Alias of :attr:`heading_rate_rad_s` (heading rate, not ground-track rate)."""
        return self.heading_rate_rad_s


class Fleet:
    """``n`` aircraft of one model with a vectorised autopilot.

    Build it with :meth:`from_poses`.  Aircraft are independent JSBSim
    instances; ``index`` ``i`` refers to the ``i``-th pose given.
    """

    def __init__(
        self,
        aircraft: Sequence[Aircraft],
        envelope: Envelope,
        trim: TrimTable,
        initial_commands: Sequence[AutopilotCommand],
        gains: AutopilotGains | None = None,
        autopilot_rate_hz: float = DEFAULT_RATE_HZ,
    ) -> None:
        if not aircraft:
            raise ValueError("a fleet needs at least one aircraft")
        if len(initial_commands) != len(aircraft):
            raise ValueError(
                f"expected {len(aircraft)} initial commands, got {len(initial_commands)}"
            )
        ratio = JSBSIM_RATE_HZ / autopilot_rate_hz if autopilot_rate_hz > 0 else math.nan
        if not math.isfinite(ratio) or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"autopilot_rate_hz must divide {JSBSIM_RATE_HZ:g} Hz evenly, "
                f"got {autopilot_rate_hz!r}"
            )
        self._aircraft = tuple(aircraft)
        self.envelope = envelope
        self.trim = trim
        self._steps_per_tick = round(ratio)
        self._dt_jsb_s = 1.0 / JSBSIM_RATE_HZ
        self._step_count = 0
        self._target_steps = 0.0
        self._autopilot = Autopilot(
            len(aircraft), envelope, trim, gains=gains, rate_hz=autopilot_rate_hz
        )
        self._autopilot.set_commands(initial_commands)
        self._runs = tuple(a._run for a in self._aircraft)
        self._getters = tuple(a._state_getters for a in self._aircraft)
        self._setters = tuple(
            (a._set_aileron, a._set_elevator, a._set_rudder, a._set_throttle)
            for a in self._aircraft
        )
        si = self._read_si()
        self._autopilot.reset(si[:, Col.AIRSPEED_M_S], si[:, Col.THROTTLE], self.time_s)

    # -- construction -------------------------------------------------------
    @classmethod
    def from_poses(
        cls,
        model: str,
        poses: Sequence[Pose],
        airspeed_m_s: float | Sequence[float],
        *,
        wind: WindConfig | Sequence[WindConfig] = CALM,
        aircraft_dirs: Sequence[Path] = (),
        envelope: Envelope | None = None,
        gains: AutopilotGains | None = None,
        autopilot_rate_hz: float = DEFAULT_RATE_HZ,
        rng: np.random.Generator | None = None,
        trim: TrimMethod = "auto",
    ) -> Fleet:
        """Trimmed aircraft of ``model`` at ``poses``, flying straight and level.

        ``airspeed_m_s`` is one true airspeed for all, or one per pose (m/s);
        ``wind`` likewise one :class:`~fdm.config.WindConfig` or one per pose.
        Each aircraft is trimmed by JSBSim at its own speed and altitude and
        starts with the command to hold them, wings level.  ``rng`` draws the
        seeds of each aircraft's turbulence (a fixed default seed sequence
        when ``None``, so runs repeat).  The envelope defaults to the model's
        envelope file, the gains to that file's ``autopilot_gains`` section
        (or the J3Cub-tuned defaults).  ``trim`` chooses how level flight is found: ``"jsbsim"``
        (JSBSim's trim, failure raises), ``"flown"`` (a trim table flown with
        the autopilot, see :mod:`fdm.trim`) or ``"auto"`` (JSBSim's, falling
        back to flown).  Raises :class:`~fdm.errors.TrimError` for a speed
        that does not trim and :class:`~fdm.errors.ModelNotFoundError` for an
        unknown model.
        """
        if trim not in ("jsbsim", "flown", "auto"):
            raise ValueError(f"trim must be 'jsbsim', 'flown' or 'auto', got {trim!r}")
        poses = list(poses)
        if not poses:
            raise ValueError("from_poses needs at least one pose")
        for i, pose in enumerate(poses):
            if not isinstance(pose, Pose):
                raise TypeError(f"poses[{i}] must be a Pose, got {type(pose).__name__}")
        speeds = (
            [float(airspeed_m_s)] * len(poses)
            if isinstance(airspeed_m_s, int | float)
            else [float(v) for v in airspeed_m_s]
        )
        if len(speeds) != len(poses):
            raise ValueError(f"expected {len(poses)} airspeeds, got {len(speeds)}")
        env = envelope if envelope is not None else load_envelope(model, tuple(aircraft_dirs))
        if gains is None:
            gains = load_gains(model, tuple(aircraft_dirs))
        generator = rng if rng is not None else np.random.default_rng(0)
        seeds = generator.integers(1, 2**31 - 1, size=len(poses))
        winds = [wind] * len(poses) if isinstance(wind, WindConfig) else list(wind)
        if len(winds) != len(poses) or not all(isinstance(w, WindConfig) for w in winds):
            raise ValueError(f"wind must be one WindConfig or {len(poses)} of them")
        mean_altitude = float(np.mean([p.altitude_msl_m for p in poses]))
        low = max(env.v_min_m_s - _TRIM_TABLE_MARGIN_M_S, 1.0)
        high = env.v_max_m_s + _TRIM_TABLE_MARGIN_M_S
        table_speeds = np.arange(low, high + 1e-9, _TRIM_TABLE_STEP_M_S).tolist()
        dirs = tuple(aircraft_dirs)
        flown: TrimTable | None = None
        if trim == "flown":
            flown = flown_trim_table(model, mean_altitude, table_speeds, env, dirs, gains)
        aircraft: list[Aircraft] = []
        commands: list[AutopilotCommand] = []
        for pose, speed, seed, air in zip(poses, speeds, seeds, winds, strict=True):
            plane = Aircraft(model, dirs)
            plane.set_wind(air, seed=int(seed))
            if flown is None:
                try:
                    plane.initialise(pose, speed)
                except TrimError as exc:
                    if trim == "jsbsim":
                        raise
                    _log.warning("%s; starting from a flown trim instead", exc)
                    flown = flown_trim_table(model, mean_altitude, table_speeds, env, dirs, gains)
            if flown is not None:
                plane.initialise(pose, speed, trim=False, guess=trim_point_at(flown, speed))
            aircraft.append(plane)
            commands.append(AutopilotCommand(speed, pose.altitude_msl_m, turn_rate_ned_rad_s=0.0))
        if flown is not None:
            table = flown
        elif trim == "jsbsim":
            table = trim_table(model, mean_altitude, table_speeds, dirs)
        else:
            table = level_trim_table(model, mean_altitude, table_speeds, env, dirs, gains)
        _log.info("fleet of %d %s at %.0f m, trimmed", len(poses), model, mean_altitude)
        return cls(aircraft, env, table, commands, gains=gains, autopilot_rate_hz=autopilot_rate_hz)

    # -- properties -----------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of aircraft."""
        return len(self._aircraft)

    def __len__(self) -> int:
        return len(self._aircraft)

    @property
    def aircraft(self) -> tuple[Aircraft, ...]:
        """The aircraft, in index order."""
        return self._aircraft

    @property
    def autopilot(self) -> Autopilot:
        """The fleet's autopilot (one vectorised instance for all aircraft)."""
        return self._autopilot

    @property
    def time_s(self) -> float:
        """Simulation time, s (whole 1/120 s JSBSim steps)."""
        return self._step_count * self._dt_jsb_s

    @property
    def commands(self) -> tuple[AutopilotCommand, ...]:
        """Commands in force, one per aircraft."""
        return self._autopilot.commands

    # -- commands ---------------------------------------------------------------
    def set_command(self, index: int, command: AutopilotCommand) -> None:
        """Command aircraft ``index``; takes effect at the next autopilot cycle."""
        self._autopilot.set_command(index, command)

    def set_commands(self, commands: Sequence[AutopilotCommand]) -> None:
        """Command every aircraft (``len(commands) == n``)."""
        self._autopilot.set_commands(commands)

    # -- stepping ----------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance every aircraft by ``dt_s`` seconds of simulation time.

        Runs as many 120 Hz JSBSim steps as bring :attr:`time_s` to the
        accumulated requested time (rounded to whole steps, the remainder
        carried to the next call), and the autopilot every
        ``120 / autopilot_rate_hz`` steps.
        """
        if not math.isfinite(dt_s) or dt_s < 0.0:
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        _install_logging_bridge()  # JSBSim's logger is per thread: this one may be new
        self._target_steps += dt_s * JSBSIM_RATE_HZ
        remaining = math.floor(self._target_steps + 1e-6) - self._step_count
        per_tick = self._steps_per_tick
        runs = self._runs
        while remaining > 0:
            phase = self._step_count % per_tick
            if phase == 0:
                self._autopilot_cycle()
            chunk = min(per_tick - phase, remaining)
            for run in runs:
                for _ in range(chunk):
                    run()
            self._step_count += chunk
            remaining -= chunk

    def _read_si(self) -> FloatArray:
        raw = np.array([get() for getters in self._getters for get in getters])
        si = raw_to_si(raw.reshape(self.n, Col.COUNT))
        if not np.isfinite(si).all():
            bad = np.flatnonzero(~np.all(np.isfinite(si), axis=1)).tolist()
            raise SimulationDivergedError(
                f"non-finite state for aircraft {bad} at t = {self.time_s:.3f} s"
            )
        return si

    def _autopilot_cycle(self) -> None:
        si = self._read_si()
        surfaces = self._autopilot.update(
            autopilot_input(si),
            self.time_s,
        )
        columns = zip(
            surfaces.aileron.tolist(),
            surfaces.elevator.tolist(),
            surfaces.rudder.tolist(),
            surfaces.throttle.tolist(),
            strict=True,
        )
        for (set_a, set_e, set_r, set_t), (a, e, r, t) in zip(self._setters, columns, strict=True):
            set_a(a)
            set_e(e)
            set_r(r)
            set_t(t)

    # -- state ---------------------------------------------------------------------
    def state(self) -> FleetState:
        """The fleet's state now (read fresh from JSBSim)."""
        si = self._read_si()
        v_ned = si[:, [Col.V_NORTH_M_S, Col.V_EAST_M_S, Col.V_DOWN_M_S]]
        wind_h = si[:, [Col.WIND_NORTH_M_S, Col.WIND_EAST_M_S]]
        vg_h = v_ned[:, :2]
        va_h = vg_h - wind_h
        vg_sq = np.maximum(np.einsum("ij,ij->i", vg_h, vg_h), 1e-6)
        psidot = si[:, Col.HEADING_RATE_RAD_S]
        course_rate = psidot * np.einsum("ij,ij->i", vg_h, va_h) / vg_sq
        commands = self._autopilot.commands
        turn = np.array(
            [math.nan if c.turn_rate_ned_rad_s is None else c.turn_rate_ned_rad_s for c in commands]
        )
        bank = np.array([math.nan if c.bank_rad is None else c.bank_rad for c in commands])
        targets = self._autopilot.targets
        return FleetState(
            time_s=self.time_s,
            latitude_rad=si[:, Col.LATITUDE_RAD],
            longitude_rad=si[:, Col.LONGITUDE_RAD],
            altitude_msl_m=si[:, Col.ALTITUDE_MSL_M],
            velocity_ned_m_s=v_ned,
            attitude_rad=si[:, [Col.ROLL_RAD, Col.PITCH_RAD, Col.YAW_RAD]],
            body_rates_rad_s=si[:, [Col.P_RAD_S, Col.Q_RAD_S, Col.R_RAD_S]],
            airspeed_m_s=si[:, Col.AIRSPEED_M_S],
            groundspeed_m_s=si[:, Col.GROUNDSPEED_M_S],
            climb_rate_m_s=si[:, Col.CLIMB_RATE_M_S],
            heading_rate_rad_s=psidot,
            course_rad=np.mod(np.arctan2(vg_h[:, 1], vg_h[:, 0]), 2.0 * np.pi),
            course_rate_rad_s=course_rate,
            throttle=si[:, Col.THROTTLE],
            wind_ned_m_s=si[:, [Col.WIND_NORTH_M_S, Col.WIND_EAST_M_S, Col.WIND_DOWN_M_S]],
            command_airspeed_m_s=np.array([c.airspeed_m_s for c in commands]),
            command_altitude_msl_m=np.array([c.altitude_msl_m for c in commands]),
            command_turn_rate_rad_s=turn,
            command_bank_rad=bank,
            bank_reference_rad=(
                targets.bank_ref_rad.copy() if targets is not None else np.zeros(self.n)
            ),
        )

"""Low-level fixed-wing autopilot, vectorised over aircraft, sans-I/O.

It is fed the aircraft states (:class:`AutopilotInput`) and the time, and
returns surface commands (:class:`SurfaceCommands`); it reads no clock and
touches no simulator, so it runs the same on JSBSim, on recorded data or on a
fake clock.  Every array has the agent axis first, shape ``(n,)``.

Loops (all saturated, with conditional-integration anti-windup):

- airspeed -> throttle: the airspeed command is clamped to the envelope and
  ramped at ``envelope.acceleration_limit_m_s2``; PI on the ramped reference
  plus the trim-table throttle and an acceleration feed-forward; the throttle
  is rate limited.
- altitude -> climb rate (P, limited; the limit shrinks when the airspeed is
  more than ``energy_speed_band_m_s`` off, so that a climb never stalls the
  aircraft nor a dive overspeeds it) -> pitch (PI on climb-rate error plus
  the trim pitch, limited) -> elevator (PI with pitch-rate damping plus the
  trim elevator).  In a turn the trim is taken at the speed of equal lift
  coefficient ``v / sqrt(n)``, ``n = 1 / cos(roll)``.
- turn rate -> bank ``phi = atan(omega V / g)`` (or a bank command directly),
  limited in angle and rate -> aileron (PI with roll-rate damping).
- rudder: sideslip feedback plus a yaw damper on the yaw rate in excess of a
  coordinated turn's.

Sign conventions are JSBSim's: + aileron rolls right, + elevator pitches nose
down, + rudder yaws nose left.  The turn rate is the heading rate (Euler yaw
rate), positive clockwise seen from above, like the NED yaw.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fdm.envelope import Envelope
from fdm.trim_data import TrimTable
from guidance.frames import bank_for_turn_rad, turn_rate_for_bank_rad_s

_log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

DEFAULT_RATE_HZ = 30.0
"""Default autopilot rate."""

_ROLL_BOUND_RAD = math.radians(70.0)


@dataclass(frozen=True)
class AutopilotCommand:
    """What one aircraft is asked to fly.

    Exactly one of ``turn_rate_ned_rad_s`` and ``bank_rad`` is given: the turn-rate
    form is what a unicycle guidance law commands (and MAVLink velocity
    setpoints map to); the bank form is a direct roll command (MAVLink
    SET_ATTITUDE_TARGET roll).
    """

    airspeed_m_s: float
    """True airspeed, m/s (clamped to the envelope by the autopilot)."""
    altitude_msl_m: float
    """Altitude above mean sea level, m."""
    turn_rate_ned_rad_s: float | None = None
    """Heading rate, rad/s, positive turning right (clamped to the envelope)."""
    bank_rad: float | None = None
    """Bank (roll) angle, rad, positive right wing down (clamped to the envelope)."""

    def __post_init__(self) -> None:
        if (self.turn_rate_ned_rad_s is None) == (self.bank_rad is None):
            raise ValueError(
                "AutopilotCommand needs exactly one of turn_rate_ned_rad_s and bank_rad, got "
                f"turn_rate_ned_rad_s={self.turn_rate_ned_rad_s!r}, bank_rad={self.bank_rad!r}"
            )
        for name in ("airspeed_m_s", "altitude_msl_m", "turn_rate_ned_rad_s", "bank_rad"):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"AutopilotCommand.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"AutopilotCommand.{name} must be finite, got {value!r}")
        if self.airspeed_m_s <= 0.0:
            raise ValueError(f"AutopilotCommand.airspeed_m_s must be > 0, got {self.airspeed_m_s}")


@dataclass(frozen=True)
class AutopilotGains:
    """Loop gains; the defaults are tuned on the JSBSim J3Cub at 25-35 m/s."""

    airspeed_kp: float = 0.25
    """Throttle per m/s of airspeed error."""
    airspeed_ki: float = 0.04
    """Throttle per m of integrated airspeed error (per m/s per s)."""
    airspeed_accel_ff: float = 0.4
    """Throttle per m/s^2 of commanded acceleration."""
    throttle_rate_limit_s: float = 1.0
    """Largest throttle change per second, 1/s."""
    altitude_kp: float = 0.35
    """Commanded climb rate per m of altitude error, 1/s."""
    climb_rate_kp: float = 1.2
    """Pitch per (climb-rate error / airspeed), rad per rad of flight-path error."""
    climb_rate_ki: float = 0.5
    """Integral of the above, 1/s."""
    energy_speed_band_m_s: float = 1.0
    """Airspeed error beyond which the allowed climb (slow) or descent (fast)
    rate shrinks, reaching zero at twice this error, m/s."""
    pitch_limit_rad: float = math.radians(15.0)
    """Largest |pitch command|, rad."""
    pitch_kp: float = 3.0
    """Elevator per rad of pitch error."""
    pitch_ki: float = 2.0
    """Elevator per rad s of integrated pitch error."""
    pitch_rate_kd: float = 0.8
    """Elevator per rad/s of pitch rate (damping)."""
    turn_rate_ki: float = 0.2
    """Bank correction per rad of integrated heading-rate error (rad/s * s)."""
    roll_kp: float = 4.0
    """Aileron per rad of roll error."""
    roll_ki: float = 1.0
    """Aileron per rad s of integrated roll error."""
    roll_rate_kd: float = 0.6
    """Aileron per rad/s of roll-rate error (damping)."""
    sideslip_k: float = 3.0
    """Rudder per rad of sideslip (rudder = -k beta, + rudder yaws nose left)."""
    yaw_rate_kd: float = 5.0
    """Rudder per rad/s of yaw rate beyond a coordinated turn's."""


@dataclass(frozen=True)
class AutopilotInput:
    """Measured state of ``n`` aircraft, arrays of shape ``(n,)``, SI units."""

    airspeed_m_s: FloatArray
    """True airspeed, m/s."""
    altitude_msl_m: FloatArray
    """Altitude MSL, m."""
    climb_rate_m_s: FloatArray
    """Rate of climb, m/s, up positive."""
    roll_rad: FloatArray
    """Roll angle, rad."""
    pitch_rad: FloatArray
    """Pitch angle, rad."""
    roll_rate_rad_s: FloatArray
    """Body roll rate p, rad/s."""
    pitch_rate_rad_s: FloatArray
    """Body pitch rate q, rad/s."""
    yaw_rate_rad_s: FloatArray
    """Body yaw rate r, rad/s."""
    heading_rate_rad_s: FloatArray
    """Heading (Euler yaw) rate, rad/s."""
    sideslip_rad: FloatArray
    """Sideslip angle, rad."""


@dataclass(frozen=True)
class SurfaceCommands:
    """Normalised surface commands for ``n`` aircraft, arrays of shape ``(n,)``."""

    aileron: FloatArray
    """-1..1, + rolls right."""
    elevator: FloatArray
    """-1..1, + pitches nose down."""
    rudder: FloatArray
    """-1..1, + yaws nose left."""
    throttle: FloatArray
    """0..1."""


@dataclass(frozen=True)
class AutopilotTargets:
    """The autopilot's internal references, arrays of shape ``(n,)`` (for logging and plots)."""

    airspeed_ref_m_s: FloatArray
    """Ramped airspeed reference, m/s."""
    climb_rate_cmd_m_s: FloatArray
    """Commanded climb rate, m/s."""
    pitch_cmd_rad: FloatArray
    """Commanded pitch, rad."""
    bank_ref_rad: FloatArray
    """Rate-limited bank reference, rad."""


class Autopilot:
    """Cascaded low-level autopilot for ``n`` aircraft of one type.

    Parameters
    ----------
    n:
        Number of aircraft.
    envelope:
        Limits applied to commands (airspeed, turn rate, bank, climb rate,
        acceleration, bank rate).
    trim:
        Level-flight trim table used as feed-forward.
    gains:
        Loop gains.
    rate_hz:
        Rate at which :meth:`update` is meant to be called; used for the first
        call and to bound the step when the time jumps.
    """

    def __init__(
        self,
        n: int,
        envelope: Envelope,
        trim: TrimTable,
        gains: AutopilotGains | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
    ) -> None:
        if n < 1:
            raise ValueError(f"Autopilot needs n >= 1 aircraft, got {n}")
        if not math.isfinite(rate_hz) or rate_hz <= 0.0:
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
        self.n = n
        self.envelope = envelope
        self.trim = trim
        self.gains = gains if gains is not None else AutopilotGains()
        self.rate_hz = rate_hz
        mid_speed = 0.5 * (envelope.v_min_m_s + envelope.v_max_m_s)
        self._commands: list[AutopilotCommand] = [
            AutopilotCommand(mid_speed, 0.0, turn_rate_ned_rad_s=0.0) for _ in range(n)
        ]
        self._cmd_airspeed = np.full(n, mid_speed)
        self._cmd_altitude = np.zeros(n)
        self._cmd_turn_rate = np.zeros(n)
        self._cmd_bank = np.zeros(n)
        self._bank_mode = np.zeros(n, dtype=bool)
        self._last_time_s: float | None = None
        self._airspeed_ref = np.full(n, mid_speed)
        self._bank_ref = np.zeros(n)
        self._throttle = np.zeros(n)
        self._i_airspeed = np.zeros(n)
        self._i_climb = np.zeros(n)
        self._i_pitch = np.zeros(n)
        self._i_turn = np.zeros(n)
        self._i_roll = np.zeros(n)
        self._targets: AutopilotTargets | None = None

    # -- commands ----------------------------------------------------------
    def set_command(self, index: int, command: AutopilotCommand) -> None:
        """Give aircraft ``index`` a new command (takes effect at the next update)."""
        if not 0 <= index < self.n:
            raise IndexError(f"aircraft index {index} out of range for {self.n} aircraft")
        if not isinstance(command, AutopilotCommand):
            raise TypeError(f"expected an AutopilotCommand, got {type(command).__name__}")
        self._commands[index] = command
        self._cmd_airspeed[index] = command.airspeed_m_s
        self._cmd_altitude[index] = command.altitude_msl_m
        if command.bank_rad is not None:
            self._bank_mode[index] = True
            self._cmd_bank[index] = command.bank_rad
            self._cmd_turn_rate[index] = 0.0
        else:
            self._bank_mode[index] = False
            self._cmd_bank[index] = 0.0
            self._cmd_turn_rate[index] = float(command.turn_rate_ned_rad_s or 0.0)

    def set_commands(self, commands: Sequence[AutopilotCommand]) -> None:
        """Give every aircraft a command; ``len(commands)`` must be ``n``."""
        if len(commands) != self.n:
            raise ValueError(f"expected {self.n} commands, got {len(commands)}")
        for index, command in enumerate(commands):
            self.set_command(index, command)

    @property
    def commands(self) -> tuple[AutopilotCommand, ...]:
        """The commands in force, one per aircraft."""
        return tuple(self._commands)

    @property
    def targets(self) -> AutopilotTargets | None:
        """Internal references of the last update (``None`` before the first)."""
        return self._targets

    # -- initialisation ------------------------------------------------------
    def reset(self, airspeed_m_s: FloatArray, throttle: FloatArray, time_s: float) -> None:
        """Start from trimmed flight: references at the measured airspeed, shape ``(n,)``.

        ``throttle`` (shape ``(n,)``) seeds the throttle rate limiter.
        """
        airspeed = _check_shape("airspeed_m_s", airspeed_m_s, self.n)
        self._airspeed_ref = airspeed.copy()
        self._throttle = _check_shape("throttle", throttle, self.n).copy()
        self._bank_ref = np.zeros(self.n)
        for integrator in (
            self._i_airspeed,
            self._i_climb,
            self._i_pitch,
            self._i_turn,
            self._i_roll,
        ):
            integrator[:] = 0.0
        # as if the previous cycle ran one period ago, so the next update at time_s is valid
        self._last_time_s = time_s - 1.0 / self.rate_hz

    # -- the loops ------------------------------------------------------------
    def update(self, state: AutopilotInput, time_s: float) -> SurfaceCommands:
        """Run one autopilot cycle at ``time_s`` (s) on the measured ``state``."""
        n = self.n
        g = self.gains
        env = self.envelope
        if self._last_time_s is None:
            dt = 1.0 / self.rate_hz
        else:
            dt = time_s - self._last_time_s
            if not dt > 0.0:
                raise ValueError(
                    f"autopilot time must increase: {time_s} after {self._last_time_s}"
                )
            dt = min(dt, 4.0 / self.rate_hz)
        self._last_time_s = time_s

        for name, value in vars(state).items():
            if np.shape(value) != (n,):
                raise ValueError(f"{name}: expected shape ({n},), got {np.shape(value)}")
        v = np.asarray(state.airspeed_m_s, dtype=np.float64)
        v_safe = np.maximum(v, 1.0)
        h = state.altitude_msl_m
        phi = state.roll_rad
        theta = state.pitch_rad
        psidot = state.heading_rate_rad_s

        # ---- airspeed -> throttle
        v_cmd = _clip(self._cmd_airspeed, env.v_min_m_s, env.v_max_m_s)
        max_dv = env.acceleration_limit_m_s2 * dt
        dv = _clip(v_cmd - self._airspeed_ref, -max_dv, max_dv)
        self._airspeed_ref = self._airspeed_ref + dv
        v_ref = self._airspeed_ref
        accel_ref = dv / dt
        e_v = v_ref - v
        # Equal-lift-coefficient speed: trim of a level turn at load factor n.
        cos_phi = np.maximum(np.cos(phi), 0.3)
        v_equiv = v_ref * np.sqrt(cos_phi)
        thr_ff = np.interp(v_ref, self.trim.airspeed_m_s, self.trim.throttle)
        thr_raw = thr_ff + g.airspeed_accel_ff * accel_ref + g.airspeed_kp * e_v + self._i_airspeed
        wind_up = ((thr_raw >= 1.0) & (e_v > 0.0)) | ((thr_raw <= 0.0) & (e_v < 0.0))
        # Hold the integrator while the reference ramps: the lag behind a ramp
        # is expected and integrating it overshoots once the ramp ends.
        ramping = np.abs(v_cmd - self._airspeed_ref) > 1e-6
        self._i_airspeed = np.where(
            wind_up | ramping,
            self._i_airspeed,
            _clip(self._i_airspeed + g.airspeed_ki * e_v * dt, -0.5, 0.5),
        )
        max_dthr = g.throttle_rate_limit_s * dt
        self._throttle = _clip(
            self._throttle + _clip(_clip(thr_raw, 0.0, 1.0) - self._throttle, -max_dthr, max_dthr),
            0.0,
            1.0,
        )

        # ---- altitude -> climb rate -> pitch -> elevator
        # Energy protection: the throttle alone cannot always hold the speed
        # in a steep climb or dive, so a speed error beyond a dead band
        # shrinks the climb (too slow) or descent (too fast) rate allowed,
        # trading height for speed instead of stalling or overspeeding.
        band = g.energy_speed_band_m_s
        up_scale = _clip(1.0 - (e_v - band) / band, 0.0, 1.0)
        down_scale = _clip(1.0 - (-e_v - band) / band, 0.0, 1.0)
        hdot_cmd = _clip(
            g.altitude_kp * (self._cmd_altitude - h),
            -env.climb_rate_limit_m_s * down_scale,
            env.climb_rate_limit_m_s * up_scale,
        )
        e_gamma = (hdot_cmd - state.climb_rate_m_s) / v_safe
        theta_ff = np.interp(v_equiv, self.trim.airspeed_m_s, self.trim.pitch_rad) * cos_phi
        theta_raw = theta_ff + g.climb_rate_kp * e_gamma + self._i_climb
        lim = g.pitch_limit_rad
        wind_up = ((theta_raw >= lim) & (e_gamma > 0.0)) | ((theta_raw <= -lim) & (e_gamma < 0.0))
        self._i_climb = np.where(
            wind_up,
            self._i_climb,
            _clip(self._i_climb + g.climb_rate_ki * e_gamma * dt, -lim, lim),
        )
        theta_cmd = _clip(theta_raw, -lim, lim)
        e_theta = theta_cmd - theta
        # body rates of a coordinated level turn at the measured bank
        # (roll bounded for the tangent: far outside the envelope it would blow up)
        phi_b = _clip(phi, -_ROLL_BOUND_RAD, _ROLL_BOUND_RAD)
        turn_rate_coord = turn_rate_for_bank_rad_s(phi_b, v_safe)
        q_turn = turn_rate_coord * np.sin(phi) * np.cos(theta)
        elev_ff = np.interp(v_equiv, self.trim.airspeed_m_s, self.trim.elevator)
        elev_raw = (
            elev_ff
            - g.pitch_kp * e_theta
            - self._i_pitch
            + g.pitch_rate_kd * (state.pitch_rate_rad_s - q_turn)
        )
        # elevator + is nose down, so a positive pitch error drives it negative
        wind_up = ((elev_raw <= -1.0) & (e_theta > 0.0)) | ((elev_raw >= 1.0) & (e_theta < 0.0))
        self._i_pitch = np.where(
            wind_up, self._i_pitch, _clip(self._i_pitch + g.pitch_ki * e_theta * dt, -1.0, 1.0)
        )
        elevator = _clip(elev_raw, -1.0, 1.0)

        # ---- turn rate (or bank) -> bank reference -> aileron
        omega_lim = np.minimum(
            env.omega_max_rad_s, turn_rate_for_bank_rad_s(env.bank_limit_rad, v_safe)
        )
        omega_cmd = _clip(self._cmd_turn_rate, -omega_lim, omega_lim)
        e_omega = omega_cmd - psidot
        phi_nominal = bank_for_turn_rad(v_safe, omega_cmd)
        phi_target = _clip(
            np.where(self._bank_mode, self._cmd_bank, phi_nominal + self._i_turn),
            -env.bank_limit_rad,
            env.bank_limit_rad,
        )
        max_dphi = env.bank_rate_limit_rad_s * dt
        dphi = _clip(phi_target - self._bank_ref, -max_dphi, max_dphi)
        self._bank_ref = self._bank_ref + dphi
        # Integrate only once the bank reference has stopped slewing: the lag
        # during a rate-limited roll-in is expected and would wind the
        # integrators up into an overshoot.
        settled = np.abs(phi_target - self._bank_ref) < 0.25 * max_dphi
        self._i_turn = np.where(
            self._bank_mode,
            0.0,
            np.where(
                settled,
                _clip(self._i_turn + g.turn_rate_ki * e_omega * dt, -0.1, 0.1),
                self._i_turn,
            ),
        )
        e_phi = self._bank_ref - phi
        p_ref = dphi / dt - turn_rate_coord * np.sin(theta)
        ail_raw = (
            g.roll_kp * e_phi + self._i_roll + g.roll_rate_kd * (p_ref - state.roll_rate_rad_s)
        )
        wind_up = ((ail_raw >= 1.0) & (e_phi > 0.0)) | ((ail_raw <= -1.0) & (e_phi < 0.0))
        self._i_roll = np.where(
            wind_up | ~settled,
            self._i_roll,
            _clip(self._i_roll + g.roll_ki * e_phi * dt, -0.5, 0.5),
        )
        aileron = _clip(ail_raw, -1.0, 1.0)

        # ---- rudder: coordination and yaw damping
        r_turn = turn_rate_coord * np.cos(phi) * np.cos(theta)
        rudder = _clip(
            -g.sideslip_k * state.sideslip_rad + g.yaw_rate_kd * (state.yaw_rate_rad_s - r_turn),
            -1.0,
            1.0,
        )

        self._targets = AutopilotTargets(
            airspeed_ref_m_s=v_ref.copy(),
            climb_rate_cmd_m_s=hdot_cmd,
            pitch_cmd_rad=theta_cmd,
            bank_ref_rad=self._bank_ref.copy(),
        )
        return SurfaceCommands(
            aileron=aileron, elevator=elevator, rudder=rudder, throttle=self._throttle.copy()
        )


def _clip(
    value: FloatArray | float, low: FloatArray | float, high: FloatArray | float
) -> FloatArray:
    # np.clip costs several microseconds per call on small arrays; this is ~1 us.
    return np.minimum(np.maximum(value, low), high)


def _check_shape(name: str, value: FloatArray, n: int) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {array.shape}")
    return array

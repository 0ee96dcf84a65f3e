"""One JSBSim aircraft behind an SI, radians, NED boundary.

:class:`Aircraft` wraps a ``jsbsim.FGFDMExec``: it loads a model by name (from
the jsbsim wheel's aircraft folder, or from project folders of custom models),
sets initial conditions from a :class:`Pose` and an airspeed with the engine
running, trims for level flight, sets wind and turbulence, steps at 120 Hz and
reports its state in SI units.  JSBSim's property strings come only from
:mod:`fdm.properties` and its imperial units are converted only through
:mod:`fdm.units`.

JSBSim's console output is routed into :mod:`logging` (logger
``fdm.aircraft.jsbsim``) instead of stdout.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import logging
import math
import os
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import jsbsim
import numpy as np
import numpy.typing as npt

from fdm import properties as prop
from fdm.autopilot import AutopilotInput
from fdm.config import CALM, WindConfig
from fdm.errors import ModelLoadError, ModelNotFoundError, PropertyMissingError, TrimError
from fdm.trim_data import TrimPoint, TrimTable
from fdm.units import fps_to_m_s, ft_to_m, m_s_to_fps, m_to_ft, rad_to_deg

_log = logging.getLogger(__name__)
_jsbsim_log = logging.getLogger(__name__ + ".jsbsim")

DEFAULT_MODEL = "J3Cub"
"""Model flown when none is named."""

JSBSIM_RATE_HZ = 120.0
"""Rate at which JSBSim is stepped."""

DEFAULT_AIRCRAFT_DIR = Path(jsbsim.get_default_root_dir()) / "aircraft"
"""The jsbsim wheel's own aircraft folder."""

CUSTOM_AIRCRAFT_DIR = Path(__file__).resolve().parent / "models"
"""Project folder of custom JSBSim models (``<dir>/<model>/<model>.xml``)."""

_TRIM_TOLERANCE_AIRSPEED_M_S = 0.5
_TRIM_TOLERANCE_FLIGHT_PATH_RAD = math.radians(0.5)


# --------------------------------------------------------------------------
# JSBSim console output -> logging
# --------------------------------------------------------------------------
class _LoggingBridge(jsbsim.FGLogger):
    """Collects one JSBSim log record and emits it to :mod:`logging`."""

    def __init__(self) -> None:
        super().__init__()
        self._parts: list[str] = []
        self._level = logging.DEBUG

    def set_level(self, level: jsbsim.LogLevel) -> None:
        self._parts = []
        # JSBSim's INFO is its chatty start-up banner: keep it at DEBUG.
        if level >= jsbsim.LogLevel.ERROR:
            self._level = logging.WARNING
        elif level >= jsbsim.LogLevel.WARN:
            self._level = logging.INFO
        else:
            self._level = logging.DEBUG

    def file_location(self, filename: str, line: int) -> None:
        self._parts.append(f"{filename}:{line}: ")

    def message(self, message: str) -> None:
        self._parts.append(message)

    def format(self, format: jsbsim.LogFormat) -> None:
        pass

    def flush(self) -> None:
        text = "".join(self._parts).strip()
        self._parts = []
        if text:
            _jsbsim_log.log(self._level, "%s", text)


_bridge_installed = threading.local()


def install_logging_bridge() -> None:
    """Route JSBSim's console output in the calling thread to :mod:`logging`.

    Done automatically by :class:`Aircraft` and :class:`~fdm.fleet.Fleet` when
    they are built or stepped; public for code that drives JSBSim from a new
    thread in other ways.
    """
    _install_logging_bridge()


def _install_logging_bridge() -> None:
    """Route this thread's JSBSim output to :mod:`logging` (JSBSim's logger is per thread)."""
    if not getattr(_bridge_installed, "done", False):
        bridge = _LoggingBridge()
        jsbsim.set_logger(bridge)
        _bridge_installed.bridge = bridge  # keep it alive as long as the thread
        _bridge_installed.done = True


@contextlib.contextmanager
def _captured_native_output() -> Iterator[None]:
    """Capture what C++ writes straight to file descriptors 1 and 2, into logging.

    A few JSBSim messages (the trim's "Sorry, wdot doesn't appear to be
    trimmable") bypass its logger.  Used only around trim, which runs at
    initialisation, so the few milliseconds of redirected descriptors do not
    hide anything else.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile(mode="w+b") as sink:
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text = sink.read().decode("utf-8", errors="replace").strip()
            if text:
                _jsbsim_log.debug("%s", text)


# --------------------------------------------------------------------------
# Value types
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Pose:
    """Where an aircraft starts: geodetic position and compass heading."""

    latitude_rad: float
    """Geodetic latitude, rad (WGS84)."""
    longitude_rad: float
    """Longitude, rad, east positive."""
    altitude_msl_m: float
    """Altitude above mean sea level, m."""
    heading_rad: float
    """Compass heading (NED yaw, clockwise from true north), rad."""

    def __post_init__(self) -> None:
        for name in ("latitude_rad", "longitude_rad", "altitude_msl_m", "heading_rad"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"Pose.{name} must be finite, got {value!r}")
        if abs(self.latitude_rad) > math.pi / 2:
            raise ValueError(f"Pose.latitude_rad must be in [-pi/2, pi/2], got {self.latitude_rad}")


@dataclass(frozen=True)
class AircraftState:
    """Kinematic state of one aircraft, SI units, NED frame."""

    time_s: float
    """Simulation time, s."""
    latitude_rad: float
    """Geodetic latitude, rad."""
    longitude_rad: float
    """Longitude, rad."""
    altitude_msl_m: float
    """Altitude above mean sea level, m."""
    velocity_ned_m_s: tuple[float, float, float]
    """Inertial velocity over ground (north, east, down), m/s."""
    attitude_rad: tuple[float, float, float]
    """Euler angles (roll, pitch, yaw), rad; yaw is the compass heading."""
    body_rates_rad_s: tuple[float, float, float]
    """Body angular rates (p, q, r), rad/s."""
    airspeed_m_s: float
    """True airspeed, m/s."""
    groundspeed_m_s: float
    """Horizontal speed over ground, m/s."""
    climb_rate_m_s: float
    """Rate of climb, m/s (up positive)."""
    heading_rate_rad_s: float
    """Rate of the compass heading (Euler yaw rate), rad/s."""
    sideslip_rad: float
    """Aerodynamic sideslip angle, rad."""
    throttle: float
    """Throttle position, 0..1."""


# --------------------------------------------------------------------------
# Model lookup
# --------------------------------------------------------------------------
def resolve_model(model: str, aircraft_dirs: Sequence[Path] = ()) -> Path:
    """Return the aircraft folder holding ``<model>/<model>.xml``.

    Searches ``aircraft_dirs`` in order, then :data:`CUSTOM_AIRCRAFT_DIR`, then
    the wheel's :data:`DEFAULT_AIRCRAFT_DIR`.  Raises
    :class:`~fdm.errors.ModelNotFoundError` naming the model and the folders.
    """
    if not model or "/" in model or "\\" in model or model.startswith("."):
        raise ModelNotFoundError(f"invalid aircraft model name {model!r}")
    searched = [*map(Path, aircraft_dirs), CUSTOM_AIRCRAFT_DIR, DEFAULT_AIRCRAFT_DIR]
    for folder in searched:
        if (folder / model / f"{model}.xml").is_file():
            return folder
    raise ModelNotFoundError(
        f"aircraft model {model!r} not found; looked for {model}/{model}.xml in "
        + ", ".join(str(f) for f in searched)
    )


# --------------------------------------------------------------------------
# The aircraft
# --------------------------------------------------------------------------
class Aircraft:
    """One JSBSim aircraft, SI at its boundary.

    Parameters
    ----------
    model:
        JSBSim model name, e.g. ``"J3Cub"``.
    aircraft_dirs:
        Extra folders of custom models searched before the project's and the
        wheel's aircraft folders.
    """

    def __init__(self, model: str = DEFAULT_MODEL, aircraft_dirs: Sequence[Path] = ()) -> None:
        _install_logging_bridge()
        aircraft_dir = resolve_model(model, aircraft_dirs)
        root = Path(jsbsim.get_default_root_dir())
        self.model = model
        self.dt_s = 1.0 / JSBSIM_RATE_HZ
        self._fdm = jsbsim.FGFDMExec(str(root))
        self._fdm.set_debug_level(0)
        ok = self._fdm.load_model_with_paths(
            model, str(aircraft_dir), str(root / "engine"), str(root / "systems")
        )
        if not ok:
            raise ModelLoadError(
                f"JSBSim failed to load aircraft model {model!r} from {aircraft_dir / model}"
            )
        self._silence_model_outputs()
        self._fdm.set_dt(self.dt_s)
        manager = self._fdm.get_property_manager()
        missing = [name for name in prop.ALL_PROPERTIES if not manager.hasNode(name)]
        if missing:
            raise PropertyMissingError(
                f"aircraft model {model!r} lacks JSBSim properties {missing}"
            )
        self._node: dict[str, jsbsim.FGPropertyNode] = {}
        for name in prop.ALL_PROPERTIES:
            node = manager.get_node(name, False)
            if node is None:
                raise PropertyMissingError(f"aircraft model {model!r} lacks property {name!r}")
            self._node[name] = node
        # Bound getters in the column order of Col, for the fleet's batch reads.
        # (a KeyError here means a Col without its property in _STATE_PROPS)
        self._state_getters = tuple(
            self._node[_STATE_PROPS[column]].get_double_value for column in range(Col.COUNT)
        )
        self._set_aileron = self._node[prop.AILERON_CMD_NORM].set_double_value
        self._set_elevator = self._node[prop.ELEVATOR_CMD_NORM].set_double_value
        self._set_rudder = self._node[prop.RUDDER_CMD_NORM].set_double_value
        self._set_throttle = self._node[prop.THROTTLE_CMD_NORM].set_double_value
        self._run = self._fdm.run
        self._wind = CALM
        _log.debug("loaded %s from %s", model, aircraft_dir)

    def _silence_model_outputs(self) -> None:
        """Point every output directive of the model at the null device and disable output.

        A model's own ``<output>`` directives are created by ``load_model``
        (c172x writes a CSV into JSBSim's root folder, inside the installed
        wheel), and ``run_ic`` opens their files even with output disabled.
        """
        index = 0
        while True:
            name = self._fdm.get_output_filename(index)
            if not self._fdm.set_output_filename(index, os.devnull):
                break
            _log.debug(
                "%s: output directive %d (%s) sent to %s", self.model, index, name, os.devnull
            )
            index += 1
        self._fdm.disable_output()

    # -- raw property access, the only place strings meet JSBSim ----------
    def _get(self, name: str) -> float:
        return float(self._node[name].get_double_value())

    def _set(self, name: str, value: float) -> None:
        self._node[name].set_double_value(float(value))

    def has_property(self, name: str) -> bool:
        """True when the loaded model has the JSBSim property ``name``."""
        return bool(self._fdm.get_property_manager().hasNode(name))

    @property
    def time_s(self) -> float:
        """Simulation time of this aircraft, s."""
        return float(self._fdm.get_sim_time())

    # -- initial conditions and trim --------------------------------------
    def initialise(
        self,
        pose: Pose,
        airspeed_m_s: float,
        *,
        trim: bool = True,
        guess: TrimPoint | None = None,
    ) -> TrimPoint:
        """Place the aircraft at ``pose`` in level flight at true ``airspeed_m_s``.

        Resets the simulation, starts the engine (magnetos both, mixture rich,
        running) and, with ``trim``, runs JSBSim's full trim for level flight.
        The trimmed pitch trim is folded into the elevator command, so that the
        autopilot commands the total elevator.  Without ``trim``, the controls
        and angle of attack come from ``guess`` (for example a flown trim, see
        :func:`fdm.trim.flown_trim_table`), or are neutral with half throttle.
        Returns the trim point (the controls in force).

        Raises :class:`~fdm.errors.TrimError` (naming aircraft, speed and
        altitude) when JSBSim's trim fails or does not give level flight at
        the requested speed.
        """
        if not math.isfinite(airspeed_m_s) or airspeed_m_s <= 0.0:
            raise ValueError(f"airspeed_m_s must be finite and > 0, got {airspeed_m_s!r}")
        self._set(prop.IC_LATITUDE_GEOD_RAD, pose.latitude_rad)
        self._set(prop.IC_LONGITUDE_RAD, pose.longitude_rad)
        self._set(prop.IC_ALTITUDE_MSL_FT, m_to_ft(pose.altitude_msl_m))
        self._set(prop.IC_HEADING_TRUE_RAD, pose.heading_rad)
        self._set(prop.IC_TRUE_AIRSPEED_FPS, m_s_to_fps(airspeed_m_s))
        self._set(prop.IC_FLIGHT_PATH_RAD, 0.0)
        self._set(prop.IC_ROLL_RAD, 0.0)
        self._set(prop.IC_ROLL_RATE_RAD_S, 0.0)
        self._set(prop.IC_PITCH_RATE_RAD_S, 0.0)
        self._set(prop.IC_YAW_RATE_RAD_S, 0.0)
        for name in (
            prop.AILERON_CMD_NORM,
            prop.ELEVATOR_CMD_NORM,
            prop.RUDDER_CMD_NORM,
            prop.PITCH_TRIM_CMD_NORM,
            prop.ROLL_TRIM_CMD_NORM,
            prop.YAW_TRIM_CMD_NORM,
        ):
            self._set(name, 0.0)
        self._set(prop.THROTTLE_CMD_NORM, 0.5)
        if guess is not None and not trim:
            self._set(prop.IC_ALPHA_RAD, guess.pitch_rad)  # level: alpha = pitch
            self._set(prop.THROTTLE_CMD_NORM, guess.throttle)
            self._set(prop.ELEVATOR_CMD_NORM, guess.elevator)
            self._set(prop.AILERON_CMD_NORM, guess.aileron)
            self._set(prop.RUDDER_CMD_NORM, guess.rudder)
        if not self._fdm.run_ic():
            raise TrimError(self.model, airspeed_m_s, pose.altitude_msl_m, "run_ic failed")
        self._set(prop.MIXTURE_CMD_NORM, 1.0)
        self._set(prop.MAGNETO_CMD, 3.0)
        self._set(prop.SET_RUNNING, -1.0)  # -1: every engine
        # Trim in calm air (JSBSim's trim fails with an initial wind set); a
        # steady uniform wind changes nothing relative to the air, so the trim
        # holds once the initial conditions are set again with the wind below.
        self._apply_wind(CALM)
        if trim:
            try:
                with _captured_native_output():
                    self._fdm.do_trim(int(prop.TrimMode.FULL))
            except jsbsim.TrimFailureError as exc:
                raise TrimError(
                    self.model, airspeed_m_s, pose.altitude_msl_m, f"JSBSim: {exc}"
                ) from exc
            achieved = fps_to_m_s(self._get(prop.TRUE_AIRSPEED_FPS))
            climb = fps_to_m_s(self._get(prop.CLIMB_RATE_FPS))
            if abs(achieved - airspeed_m_s) > _TRIM_TOLERANCE_AIRSPEED_M_S or (
                abs(math.asin(max(-1.0, min(1.0, climb / max(achieved, 1.0)))))
                > _TRIM_TOLERANCE_FLIGHT_PATH_RAD
            ):
                raise TrimError(
                    self.model,
                    airspeed_m_s,
                    pose.altitude_msl_m,
                    f"trim ended at {achieved:.2f} m/s climbing {climb:.2f} m/s",
                )
            elevator = self._get(prop.ELEVATOR_CMD_NORM) + self._get(prop.PITCH_TRIM_CMD_NORM)
            self._set(prop.PITCH_TRIM_CMD_NORM, 0.0)
            self._set(prop.ELEVATOR_CMD_NORM, elevator)
        wind = self._wind
        if wind.wind_north_m_s or wind.wind_east_m_s or wind.wind_down_m_s:
            self._reinitialise_in_wind(pose, airspeed_m_s)
        self._apply_wind(wind)
        if self._get(prop.ENGINE_SET_RUNNING) < 0.5:
            raise TrimError(self.model, airspeed_m_s, pose.altitude_msl_m, "engine not running")
        point = TrimPoint(
            airspeed_m_s=airspeed_m_s,
            altitude_msl_m=pose.altitude_msl_m,
            throttle=self._get(prop.THROTTLE_CMD_NORM),
            elevator=self._get(prop.ELEVATOR_CMD_NORM),
            aileron=self._get(prop.AILERON_CMD_NORM),
            rudder=self._get(prop.RUDDER_CMD_NORM),
            pitch_rad=self._get(prop.PITCH_RAD),
        )
        _log.debug("initialised %s: %s", self.model, point)
        return point

    def _reinitialise_in_wind(self, pose: Pose, airspeed_m_s: float) -> None:
        """Set the initial conditions again, same air-relative state, in the steady wind.

        Ground velocity = air velocity (along the heading, at the trimmed
        pitch, level) + wind; controls and engine are kept.
        """
        wind = self._wind
        pitch = self._get(prop.PITCH_RAD)
        air_north = airspeed_m_s * math.cos(pose.heading_rad)
        air_east = airspeed_m_s * math.sin(pose.heading_rad)
        horizontal = math.hypot(wind.wind_north_m_s, wind.wind_east_m_s)
        self._set(prop.IC_WIND_SPEED_FPS, m_s_to_fps(horizontal))
        self._set(
            prop.IC_WIND_DIRECTION_DEG,
            rad_to_deg(math.atan2(wind.wind_east_m_s, wind.wind_north_m_s)),
        )
        self._set(prop.IC_HEADING_TRUE_RAD, pose.heading_rad)
        self._set(prop.IC_PITCH_RAD, pitch)
        self._set(prop.IC_ROLL_RAD, 0.0)
        self._set(prop.IC_V_NORTH_FPS, m_s_to_fps(air_north + wind.wind_north_m_s))
        self._set(prop.IC_V_EAST_FPS, m_s_to_fps(air_east + wind.wind_east_m_s))
        self._set(prop.IC_V_DOWN_FPS, m_s_to_fps(wind.wind_down_m_s))
        if not self._fdm.run_ic():
            raise TrimError(self.model, airspeed_m_s, pose.altitude_msl_m, "run_ic in wind failed")
        achieved = fps_to_m_s(self._get(prop.TRUE_AIRSPEED_FPS))
        if abs(achieved - airspeed_m_s) > _TRIM_TOLERANCE_AIRSPEED_M_S:
            raise TrimError(
                self.model,
                airspeed_m_s,
                pose.altitude_msl_m,
                f"airspeed {achieved:.2f} m/s after setting the wind",
            )

    # -- atmosphere --------------------------------------------------------
    def set_wind(self, wind: WindConfig, seed: int | None = None) -> None:
        """Set steady NED wind and milspec (Dryden) turbulence.

        Set before :meth:`initialise`, the aircraft starts trimmed in the wind
        (same airspeed, ground velocity shifted by the wind); set in flight,
        it acts as a sudden gust.

        ``seed`` seeds JSBSim's turbulence noise for this aircraft, so that
        aircraft of a fleet see independent turbulence.
        """
        if seed is not None:
            self._set(prop.RANDOM_SEED, float(seed))
        self._wind = wind
        self._apply_wind(wind)

    def _apply_wind(self, wind: WindConfig) -> None:
        self._set(prop.WIND_NORTH_FPS, m_s_to_fps(wind.wind_north_m_s))
        self._set(prop.WIND_EAST_FPS, m_s_to_fps(wind.wind_east_m_s))
        self._set(prop.WIND_DOWN_FPS, m_s_to_fps(wind.wind_down_m_s))
        if wind.has_turbulence:
            self._set(prop.TURBULENCE_TYPE, float(prop.TurbulenceType.MILSPEC))
            self._set(
                prop.TURBULENCE_WINDSPEED_20FT_FPS, m_s_to_fps(wind.turbulence_windspeed_20ft_m_s)
            )
            self._set(prop.TURBULENCE_SEVERITY, float(wind.turbulence_severity))
        else:
            self._set(prop.TURBULENCE_TYPE, float(prop.TurbulenceType.NONE))
            self._set(prop.TURBULENCE_WINDSPEED_20FT_FPS, 0.0)
            self._set(prop.TURBULENCE_SEVERITY, 0.0)

    @property
    def wind(self) -> WindConfig:
        """The wind configuration in force."""
        return self._wind

    def total_wind_ned_m_s(self) -> tuple[float, float, float]:
        """Steady wind plus turbulence now, (north, east, down), m/s."""
        return (
            fps_to_m_s(self._get(prop.TOTAL_WIND_NORTH_FPS)),
            fps_to_m_s(self._get(prop.TOTAL_WIND_EAST_FPS)),
            fps_to_m_s(self._get(prop.TOTAL_WIND_DOWN_FPS)),
        )

    # -- controls and stepping --------------------------------------------
    def set_controls(self, aileron: float, elevator: float, rudder: float, throttle: float) -> None:
        """Write surface commands: normalised -1..1 (throttle 0..1).

        Signs are JSBSim's: + aileron rolls right, + elevator pitches nose
        down, + rudder yaws nose left.
        """
        self._set_aileron(aileron)
        self._set_elevator(elevator)
        self._set_rudder(rudder)
        self._set_throttle(throttle)

    def run(self, steps: int = 1) -> None:
        """Advance ``steps`` JSBSim steps of :attr:`dt_s` each."""
        _install_logging_bridge()  # JSBSim's logger is per thread: this one may be new
        run = self._run
        for _ in range(steps):
            run()

    # -- state --------------------------------------------------------------
    def read_raw(self) -> list[float]:
        """JSBSim values in the column order of :class:`Col`, JSBSim units.

        For :mod:`fdm.fleet`'s batch reads; convert with :func:`raw_to_si`.
        """
        return [get() for get in self._state_getters]

    def state(self) -> AircraftState:
        """The current state in SI units."""
        si = raw_to_si(np.asarray([self.read_raw()], dtype=np.float64))
        return AircraftState(
            time_s=self.time_s,
            latitude_rad=float(si[0, Col.LATITUDE_RAD]),
            longitude_rad=float(si[0, Col.LONGITUDE_RAD]),
            altitude_msl_m=float(si[0, Col.ALTITUDE_MSL_M]),
            velocity_ned_m_s=(
                float(si[0, Col.V_NORTH_M_S]),
                float(si[0, Col.V_EAST_M_S]),
                float(si[0, Col.V_DOWN_M_S]),
            ),
            attitude_rad=(
                float(si[0, Col.ROLL_RAD]),
                float(si[0, Col.PITCH_RAD]),
                float(si[0, Col.YAW_RAD]),
            ),
            body_rates_rad_s=(
                float(si[0, Col.P_RAD_S]),
                float(si[0, Col.Q_RAD_S]),
                float(si[0, Col.R_RAD_S]),
            ),
            airspeed_m_s=float(si[0, Col.AIRSPEED_M_S]),
            groundspeed_m_s=float(si[0, Col.GROUNDSPEED_M_S]),
            climb_rate_m_s=float(si[0, Col.CLIMB_RATE_M_S]),
            heading_rate_rad_s=float(si[0, Col.HEADING_RATE_RAD_S]),
            sideslip_rad=float(si[0, Col.BETA_RAD]),
            throttle=float(si[0, Col.THROTTLE]),
        )


# --------------------------------------------------------------------------
# Batch state layout (named columns, never bare indices)
# --------------------------------------------------------------------------
class Col:
    """Column of each quantity in the arrays of :func:`raw_to_si`."""

    LATITUDE_RAD = 0
    LONGITUDE_RAD = 1
    ALTITUDE_MSL_M = 2
    V_NORTH_M_S = 3
    V_EAST_M_S = 4
    V_DOWN_M_S = 5
    ROLL_RAD = 6
    PITCH_RAD = 7
    YAW_RAD = 8
    P_RAD_S = 9
    Q_RAD_S = 10
    R_RAD_S = 11
    AIRSPEED_M_S = 12
    GROUNDSPEED_M_S = 13
    CLIMB_RATE_M_S = 14
    HEADING_RATE_RAD_S = 15
    BETA_RAD = 16
    THROTTLE = 17
    WIND_NORTH_M_S = 18
    WIND_EAST_M_S = 19
    WIND_DOWN_M_S = 20
    COUNT = 21
    """Number of columns."""


_STATE_PROPS: dict[int, str] = {
    Col.LATITUDE_RAD: prop.LATITUDE_GEOD_RAD,
    Col.LONGITUDE_RAD: prop.LONGITUDE_RAD,
    Col.ALTITUDE_MSL_M: prop.ALTITUDE_MSL_FT,
    Col.V_NORTH_M_S: prop.V_NORTH_FPS,
    Col.V_EAST_M_S: prop.V_EAST_FPS,
    Col.V_DOWN_M_S: prop.V_DOWN_FPS,
    Col.ROLL_RAD: prop.ROLL_RAD,
    Col.PITCH_RAD: prop.PITCH_RAD,
    Col.YAW_RAD: prop.HEADING_RAD,
    Col.P_RAD_S: prop.ROLL_RATE_RAD_S,
    Col.Q_RAD_S: prop.PITCH_RATE_RAD_S,
    Col.R_RAD_S: prop.YAW_RATE_RAD_S,
    Col.AIRSPEED_M_S: prop.TRUE_AIRSPEED_FPS,
    Col.GROUNDSPEED_M_S: prop.GROUNDSPEED_FPS,
    Col.CLIMB_RATE_M_S: prop.CLIMB_RATE_FPS,
    Col.HEADING_RATE_RAD_S: prop.HEADING_RATE_RAD_S,
    Col.BETA_RAD: prop.BETA_RAD,
    Col.THROTTLE: prop.THROTTLE_POS_NORM,
    Col.WIND_NORTH_M_S: prop.TOTAL_WIND_NORTH_FPS,
    Col.WIND_EAST_M_S: prop.TOTAL_WIND_EAST_FPS,
    Col.WIND_DOWN_M_S: prop.TOTAL_WIND_DOWN_FPS,
}
"""JSBSim property read into each :class:`Col` column."""


# Columns given in feet or feet per second; everything else is already SI.
_FEET_COLUMNS = np.array(
    [
        Col.ALTITUDE_MSL_M,
        Col.V_NORTH_M_S,
        Col.V_EAST_M_S,
        Col.V_DOWN_M_S,
        Col.AIRSPEED_M_S,
        Col.GROUNDSPEED_M_S,
        Col.CLIMB_RATE_M_S,
        Col.WIND_NORTH_M_S,
        Col.WIND_EAST_M_S,
        Col.WIND_DOWN_M_S,
    ]
)


_SI_SCALE = np.ones(Col.COUNT)
_SI_SCALE[_FEET_COLUMNS] = ft_to_m(1.0)


def raw_to_si(raw: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Convert a ``(n, Col.COUNT)`` array of :meth:`Aircraft.read_raw` rows to SI.

    Feet and feet per second become metres and m/s (the factor is
    :func:`fdm.units.ft_to_m`); the heading is wrapped to [0, 2 pi).
    Returns a new array.
    """
    si = np.asarray(raw, dtype=np.float64) * _SI_SCALE
    si[:, Col.YAW_RAD] %= 2.0 * np.pi
    return si


def autopilot_input(si: npt.NDArray[np.float64]) -> AutopilotInput:
    """The autopilot's measurements from ``(n, Col.COUNT)`` SI rows (see :func:`raw_to_si`)."""
    return AutopilotInput(
        airspeed_m_s=si[:, Col.AIRSPEED_M_S],
        altitude_msl_m=si[:, Col.ALTITUDE_MSL_M],
        climb_rate_m_s=si[:, Col.CLIMB_RATE_M_S],
        roll_rad=si[:, Col.ROLL_RAD],
        pitch_rad=si[:, Col.PITCH_RAD],
        roll_rate_rad_s=si[:, Col.P_RAD_S],
        pitch_rate_rad_s=si[:, Col.Q_RAD_S],
        yaw_rate_rad_s=si[:, Col.R_RAD_S],
        heading_rate_rad_s=si[:, Col.HEADING_RATE_RAD_S],
        sideslip_rad=si[:, Col.BETA_RAD],
    )


# --------------------------------------------------------------------------
# Trim table
# --------------------------------------------------------------------------
@functools.lru_cache(maxsize=32)
def _trim_table_cached(
    model: str, aircraft_dirs: tuple[Path, ...], altitude_msl_m: float, speeds: tuple[float, ...]
) -> TrimTable:
    aircraft = Aircraft(model, aircraft_dirs)
    pose = Pose(0.0, 0.0, altitude_msl_m, 0.0)
    rows: list[TrimPoint] = []
    for speed in speeds:
        try:
            rows.append(aircraft.initialise(pose, speed))
        except TrimError as exc:
            _log.info("trim table for %s: skipping %.1f m/s (%s)", model, speed, exc.reason)
    if len(rows) < 2:
        raise TrimError(model, speeds[0], altitude_msl_m, "fewer than two speeds trimmed")
    _log.info(
        "trim table for %s at %.0f m: %d speeds %.1f..%.1f m/s",
        model,
        altitude_msl_m,
        len(rows),
        rows[0].airspeed_m_s,
        rows[-1].airspeed_m_s,
    )
    return TrimTable(
        model=model,
        altitude_msl_m=altitude_msl_m,
        airspeed_m_s=np.array([r.airspeed_m_s for r in rows]),
        throttle=np.array([r.throttle for r in rows]),
        elevator=np.array([r.elevator for r in rows]),
        pitch_rad=np.array([r.pitch_rad for r in rows]),
    )


def trim_table(
    model: str,
    altitude_msl_m: float,
    speeds_m_s: Sequence[float],
    aircraft_dirs: Sequence[Path] = (),
) -> TrimTable:
    """Level-flight trim at each of ``speeds_m_s`` (m/s, increasing), by JSBSim's trim.

    Cached per model and altitude (rounded to 50 m) for the life of the process.
    Speeds at which the trim fails are left out; fewer than two trimmed
    speeds raise :class:`~fdm.errors.TrimError`.
    """
    speeds = tuple(float(s) for s in speeds_m_s)
    if len(speeds) < 2 or any(b <= a for a, b in itertools.pairwise(speeds)):
        raise ValueError(f"speeds_m_s must be at least two increasing speeds, got {speeds}")
    altitude_key = 50.0 * round(altitude_msl_m / 50.0)
    return _trim_table_cached(model, tuple(Path(d) for d in aircraft_dirs), altitude_key, speeds)

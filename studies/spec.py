"""Study files: which mission, which model, what to vary, how many flights, what to record.

A study file is YAML, loaded with safe_load; unknown keys, empty ranges, parameters the
model cannot vary and a model the mission cannot fly are each a StudyError naming the
file and the key, raised before any flight starts. Example (missions/studies/)::

    name: triangle-conjecture
    mission: ../triangle.yaml        # relative to the study file
    model: unicycle                  # unicycle | jsbsim | memory
    flights: 1000
    seed: 1
    flights_per_task: 100            # optional: flights per task sent to a worker
    duration_s: 150.0                # optional: overrides simulation.duration_s
    lag:                             # optional, unicycle only: the autopilot's lags
      speed_time_constant_s: 2.0     #   tau_v, s
      turn_rate_time_constant_s: 0.7 #   tau_omega, s
      max_acceleration_m_s2: 0.6     #   optional ramp limit on the flown speed, m/s^2
    parameters:
      initial:                       # random starts, drawn per flight
        east_m: [-20.0, 20.0]
        north_m: [-20.0, 20.0]
        heading_deg: [0.0, 360.0]
        min_separation_m: 1.0
      gain_scale: {range: [0.5, 2.0]}     # uniform in [low, high)
      speed_m_s: {values: [3.5, 4.0]}     # one of the values, uniformly
      turn_gain_rad_per_m: {values: [0.5, 1.0]}
      scale_gain_per_s: {range: [0.5, 2.0]}  # only for a mission with a scale_term
    record:
      sample_step_s: 0.5             # metrics are taken on samples this far apart
      nonconverged_missions: true    # write a mission file per flight that did not converge
      worst_flight_figure: true
"""

from __future__ import annotations

import difflib
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NoReturn

import yaml

from guidance.simulator import ActuatorLag
from studies.errors import StudyError

ModelName = Literal["unicycle", "jsbsim", "memory"]
MODELS: tuple[ModelName, ...] = ("unicycle", "jsbsim", "memory")
"""unicycle: guidance.simulator.simulate_batch, many flights per array; jsbsim:
closed_loop.runner.fly_mission; memory: the full MAVLink loop in one process
(closed_loop.mavlink_memory.memory_network), deterministic."""

PARAMETERS: dict[str, tuple[ModelName, ...]] = {
    "gain_scale": MODELS,
    "speed_m_s": MODELS,
    "turn_gain_rad_per_m": MODELS,
    "scale_gain_per_s": MODELS,
    "wind_north_m_s": ("jsbsim", "memory"),
    "wind_east_m_s": ("jsbsim", "memory"),
    "turbulence_severity": ("jsbsim", "memory"),
    "link_loss_percent": ("memory",),
    "link_delay_ms": ("memory",),
}
"""Scalar parameters a study may vary -> the models that can fly them (the unicycle has
no air mass and no links). The initial poses are the ``initial`` parameter."""

INTEGER_PARAMETERS = frozenset({"turbulence_severity"})
POSITIVE_PARAMETERS = frozenset(
    {"gain_scale", "speed_m_s", "turn_gain_rad_per_m", "scale_gain_per_s"}
)
"""Parameters whose every value must be > 0 (guidance.gain_scale, guidance.speed_m_s,
guidance.turn_gain_rad_per_m, guidance.scale_term.gain_per_s)."""
TURBULENCE_WINDSPEED_20FT_M_S = 10.0
"""Wind speed at 20 ft that sets the turbulence intensity when a study varies the
severity and the mission gives no turbulence of its own, m/s."""


@dataclass(frozen=True)
class Distribution:
    """How one scalar parameter is drawn per flight."""

    values: tuple[float, ...] | None
    """Draw one of these uniformly, or None for a range."""
    low: float = 0.0
    """Lower end of the uniform range (with values None)."""
    high: float = 0.0
    """Upper end of the uniform range, exclusive."""


@dataclass(frozen=True)
class InitialSpread:
    """Random initial poses: every agent uniformly in a box, headings uniformly."""

    east_m: tuple[float, float]
    """Range of the east coordinate in the mission's ENU frame, m."""
    north_m: tuple[float, float]
    """Range of the north coordinate, m."""
    heading_deg: tuple[float, float]
    """Range of the compass heading, deg."""
    min_separation_m: float
    """Draws with two agents closer than this are drawn again, m."""


@dataclass(frozen=True)
class RecordSpec:
    """What a study keeps beyond the table."""

    sample_step_s: float | None
    """Spacing of the samples the metrics are taken on, s (None: every step)."""
    nonconverged_missions: bool
    """Write a mission file reproducing each flight that did not converge."""
    worst_flight_figure: bool
    """Fly the worst flight again after the study and plot its trajectories."""


@dataclass(frozen=True)
class StudySpec:
    """A study as its file gives it."""

    name: str
    """Short name, used for the output directory."""
    source: str
    """The study file."""
    mission_path: Path
    """The mission flown (resolved against the study file's folder)."""
    model: ModelName
    """Which model flies the flights."""
    flights: int
    """Number of flights."""
    seed: int
    """Seed of the generator of every flight's inputs (flight k uses [seed, k])."""
    flights_per_task: int
    """Flights handed to a worker at once (and written to disk at once)."""
    duration_s: float | None
    """Length of every flight, s, or None for the mission's."""
    initial: InitialSpread | None
    """Random starts, or None for the mission's own initial poses."""
    parameters: dict[str, Distribution]
    """Varied scalar parameters (keys of PARAMETERS), in PARAMETERS order."""
    record: RecordSpec
    """What to keep."""
    content_hash: str
    """SHA-256 of the study's content: a resumed study must have the same."""
    lag: ActuatorLag | None = None
    """The autopilot's lags the unicycle flies its commands through (None: none)."""

    @property
    def varied(self) -> tuple[str, ...]:
        """Names of the varied parameters, ``initial`` first if the starts are drawn."""
        return (("initial",) if self.initial is not None else ()) + tuple(self.parameters)


class _Section:
    """Typed access to one mapping of a study file; errors name the file and the key."""

    def __init__(self, source: str, path: str, data: Any) -> None:
        self.source, self.path = source, path
        if not isinstance(data, dict):
            self.fail(path or "(top level)", f"expected a mapping, got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def fail(self, key: str, message: str) -> NoReturn:
        raise StudyError(f"{self.source}: {key}: {message}")

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        self.used.add(name)
        return self.data.get(name) is not None

    def raw(self, name: str) -> Any:
        if name not in self.data:
            self.fail(self.key(name), "missing")
        self.used.add(name)
        return self.data[name]

    def number(self, name: str, positive: bool = False) -> float:
        return self.to_number(self.key(name), self.raw(name), positive)

    def to_number(self, key: str, value: Any, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"expected a number, got {value!r}")
        if value != value or value in (float("inf"), float("-inf")):
            self.fail(key, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(key, f"must be positive, got {value!r}")
        return float(value)

    def integer(self, name: str, minimum: int) -> int:
        value = self.raw(name)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(self.key(name), f"expected an integer, got {value!r}")
        if value < minimum:
            self.fail(self.key(name), f"must be >= {minimum}, got {value}")
        return int(value)

    def text(self, name: str) -> str:
        value = self.raw(name)
        if not isinstance(value, str) or not value:
            self.fail(self.key(name), f"expected a non-empty string, got {value!r}")
        return value

    def boolean(self, name: str, default: bool) -> bool:
        if not self.has(name):
            return default
        value = self.raw(name)
        if not isinstance(value, bool):
            self.fail(self.key(name), f"expected true or false, got {value!r}")
        return value

    def interval(self, name: str) -> tuple[float, float]:
        value = self.raw(name)
        key = self.key(name)
        if not isinstance(value, list) or len(value) != 2:
            self.fail(key, f"expected [low, high], got {value!r}")
        low, high = (self.to_number(key, x) for x in value)
        if not low < high:
            self.fail(key, f"an empty range: expected low < high, got {value!r}")
        return low, high

    def section(self, name: str) -> _Section:
        return _Section(self.source, self.key(name), self.raw(name))

    def close(self, known: tuple[str, ...] | None = None) -> None:
        names = sorted(self.used if known is None else set(known) | self.used)
        for k in self.data:
            if k not in self.used:
                close = difflib.get_close_matches(str(k), names, n=1, cutoff=0.6)
                hint = f"did you mean {close[0]!r}? " if close else ""
                self.fail(self.key(str(k)), f"unknown key ({hint}known: {names})")


def load_study(path: str | Path) -> StudySpec:
    """Load and check a study file; StudyError naming the file and the key if it is bad.

    The mission itself is loaded (and checked against the model) by
    :func:`studies.engine.prepare`, also before any flight.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise StudyError(f"{source}: cannot read the study file: {err}") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise StudyError(f"{source}: not valid YAML: {err}") from err
    return parse_study(data, source)


def parse_study(data: Any, source: str) -> StudySpec:
    """A study from its loaded YAML; ``source`` names it in errors and anchors the mission."""
    root = _Section(source, "", data)
    name = root.text("name")
    mission_path = Path(root.text("mission")).expanduser()
    if not mission_path.is_absolute():
        mission_path = Path(source).parent / mission_path
    if not mission_path.is_file():
        root.fail("mission", f"no mission file at {mission_path}")
    model_raw = root.text("model")
    if model_raw not in MODELS:
        root.fail("model", f"expected one of {list(MODELS)}, got {model_raw!r}")
    model: ModelName = model_raw
    flights = root.integer("flights", 1)
    seed = root.integer("seed", 0)
    default_per_task = 100 if model == "unicycle" else 1
    per_task = root.integer("flights_per_task", 1) if root.has("flights_per_task") else None
    duration = root.number("duration_s", positive=True) if root.has("duration_s") else None

    initial: InitialSpread | None = None
    parameters: dict[str, Distribution] = {}
    if root.has("parameters"):
        section = root.section("parameters")
        if section.has("initial"):
            initial = _initial(section.section("initial"))
        for parameter, models in PARAMETERS.items():
            if not section.has(parameter):
                continue
            if model not in models:
                section.fail(
                    section.key(parameter),
                    f"the {model} model cannot vary {parameter} (models that can: "
                    f"{', '.join(models)})",
                )
            parameters[parameter] = _distribution(section.section(parameter), parameter)
        section.close(("initial", *PARAMETERS))
    record = RecordSpec(None, True, True)
    if root.has("record"):
        r = root.section("record")
        record = RecordSpec(
            r.number("sample_step_s", positive=True) if r.has("sample_step_s") else None,
            r.boolean("nonconverged_missions", True),
            r.boolean("worst_flight_figure", True),
        )
        r.close(("sample_step_s", "nonconverged_missions", "worst_flight_figure"))
    lag: ActuatorLag | None = None
    if root.has("lag"):
        if model != "unicycle":
            root.fail("lag", f"only the unicycle model flies lags (the {model} model has its own)")
        lag = _lag(root.section("lag"))
    root.close()
    content_hash = hashlib.sha256(
        json.dumps(data, sort_keys=True, default=str).encode("utf-8")
    ).hexdigest()
    return StudySpec(
        name=name,
        source=source,
        mission_path=mission_path,
        model=model,
        flights=flights,
        seed=seed,
        flights_per_task=default_per_task if per_task is None else per_task,
        duration_s=duration,
        initial=initial,
        parameters=parameters,
        record=record,
        content_hash=content_hash,
        lag=lag,
    )


def _lag(section: _Section) -> ActuatorLag:
    accel = (
        section.number("max_acceleration_m_s2", positive=True)
        if section.has("max_acceleration_m_s2")
        else None
    )
    lag = ActuatorLag(
        section.number("speed_time_constant_s", positive=True),
        section.number("turn_rate_time_constant_s", positive=True),
        accel,
    )
    section.close()
    return lag


def _initial(section: _Section) -> InitialSpread:
    spread = InitialSpread(
        east_m=section.interval("east_m"),
        north_m=section.interval("north_m"),
        heading_deg=section.interval("heading_deg"),
        min_separation_m=(
            section.number("min_separation_m") if section.has("min_separation_m") else 0.0
        ),
    )
    if spread.min_separation_m < 0:
        section.fail(section.key("min_separation_m"), "must be >= 0")
    section.close()
    return spread


def _distribution(section: _Section, parameter: str) -> Distribution:
    has_values, has_range = section.has("values"), section.has("range")
    if has_values == has_range:
        section.fail(section.path, "give exactly one of values: [...] or range: [low, high]")
    if has_range:
        low, high = section.interval("range")
        if parameter in INTEGER_PARAMETERS:
            section.fail(section.key("range"), f"{parameter} takes values: [...] (integers)")
        if parameter in POSITIVE_PARAMETERS and low <= 0:
            section.fail(section.key("range"), f"must be positive, got [{low:g}, {high:g}]")
        if parameter.startswith("link_") and low < 0:
            section.fail(section.key("range"), f"must be >= 0, got [{low:g}, {high:g}]")
        section.close()
        return Distribution(None, low, high)
    raw = section.raw("values")
    key = section.key("values")
    if not isinstance(raw, list) or not raw:
        section.fail(key, f"an empty range: expected a non-empty list, got {raw!r}")
    values = tuple(section.to_number(f"{key}[{k}]", v) for k, v in enumerate(raw))
    for k, value in enumerate(values):
        if parameter in INTEGER_PARAMETERS and value != int(value):
            section.fail(f"{key}[{k}]", f"{parameter} takes integers, got {value!r}")
        if parameter == "turbulence_severity" and not 0 <= value <= 7:
            section.fail(f"{key}[{k}]", f"expected a severity 0..7, got {value!r}")
        if parameter in POSITIVE_PARAMETERS and value <= 0:
            section.fail(f"{key}[{k}]", f"must be positive, got {value!r}")
        if parameter.startswith("link_") and value < 0:
            section.fail(f"{key}[{k}]", f"must be >= 0, got {value!r}")
    section.close()
    return Distribution(values)

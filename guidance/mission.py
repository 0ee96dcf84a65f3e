"""Mission files: YAML, loaded with safe_load into frozen dataclasses.

Every key carries its unit. Unknown keys, wrong types, missing fields, agent
indices out of range, a disconnected graph and coincident agents are each a
MissionError naming the file and the key. Agents are numbered from 0 (the
MAVLink system id of agent i is i + 1).
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NoReturn

import numpy as np
import yaml
from numpy.typing import NDArray

from guidance.control_laws import (
    SHAPINGS,
    DubinsLimits,
    FormationLaw,
    LawParameters,
    OrientationTerm,
    ScaleTerm,
)
from guidance.errors import GraphError, MissionError, RouteError
from guidance.formation import Formation, coincident_pairs
from guidance.frames import GeodeticOrigin, compass_deg_to_enu_yaw_rad, unit_vector
from guidance.gain_record import DESIGN_FORMS, DesignForm, GainDesign
from guidance.graph import SensingGraph
from guidance.member_loss import MemberLossConfig
from guidance.navigation import (
    CORNERS,
    FILLET_RAMP_S,
    RIGID_TURN_MARGIN,
    CornerFillet,
    DirectionPlan,
    rigid_turn_rate_bound_rad_s,
)
from guidance.safety import BARRIERS, SafetyConfig
from guidance.shape_sequence import SequenceLaw, ShapeSequence, ShapeStage

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

MAX_MISSION_BYTES = 4 * 1024 * 1024
"""Largest mission file read, bytes."""
MAX_MISSION_NODES = 1_000_000
"""Most values (scalars, lists, mappings) a mission may hold with YAML aliases expanded."""
QUOTE_CHARS = 80
"""Most characters of a bad value quoted in an error message."""
DEFAULT_LATENCY_REFERENCE_S = 1.0
"""Default ``guidance.latency_reference_s``, s: telemetry radios and SITL links measure well
under it (their missions fly the gains as designed); a link slower than this gets gains
scaled by 1 / latency (docs/robustness.md)."""
_SAFE_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader when PyYAML has it (about 10x faster), else the pure-Python one."""
IntegratorName = Literal["rk4", "ode45"]
INTEGRATORS: tuple[IntegratorName, ...] = ("rk4", "ode45")


@dataclass(frozen=True)
class ScaleTermConfig:
    """The fixed-scale term of (9) as the mission gives it."""

    term: ScaleTerm
    """Shaping function and gain."""
    edge_distances_m: tuple[float, ...]
    """Desired distance d*_ij for each graph edge (in the graph's edge order), m."""


@dataclass(frozen=True)
class InitialPoses:
    """Where the agents start."""

    poses: FloatArray
    """(n, 3) [east_m, north_m, yaw_rad]: ENU, yaw from east counter-clockwise."""
    seed: int | None
    """The seed the poses were drawn from, or None when they were given."""


@dataclass(frozen=True)
class AircraftConfig:
    """How the flight-dynamics runs fly the mission (absent for kinematic-only missions)."""

    model: str
    """JSBSim model name (for example J3Cub)."""
    altitude_msl_m: float
    """Commanded altitude of every aircraft, m above mean sea level."""
    origin: GeodeticOrigin
    """Geodetic point of the mission's ENU origin."""
    layers_msl_m: tuple[float, ...] | None = None
    """Altitude layer of each agent (``aircraft.altitude_layers_m``), m above mean sea
    level, agent order; None: every aircraft at ``altitude_msl_m``."""

    def altitude_of(self, agent: int) -> float:
        """The altitude agent ``agent`` flies at, m above mean sea level."""
        return self.altitude_msl_m if self.layers_msl_m is None else self.layers_msl_m[agent]

    def altitudes_msl_m(self, n: int) -> FloatArray:
        """(n,) altitude each agent flies at, m above mean sea level."""
        if self.layers_msl_m is None:
            return np.full(n, self.altitude_msl_m)
        return np.array(self.layers_msl_m, dtype=float)


@dataclass(frozen=True)
class MissionTurbulence:
    """JSBSim's milspec (Dryden) turbulence."""

    severity: int
    """Probability-of-exceedance severity index, 1 (light) to 7."""
    windspeed_20ft_m_s: float
    """Wind speed at 20 ft above ground that sets the turbulence intensity, m/s."""


@dataclass(frozen=True)
class MissionWind:
    """Steady wind and optional turbulence."""

    north_m_s: float
    """Wind velocity towards north, m/s (the air moves this way)."""
    east_m_s: float
    """Wind velocity towards east, m/s."""
    down_m_s: float
    """Wind velocity downwards, m/s."""
    turbulence: MissionTurbulence | None
    """Turbulence, or None for steady air."""


FaultLink = Literal["autopilot", "shared"]
FAULT_LINKS: tuple[FaultLink, ...] = ("autopilot", "shared")
FaultDirection = Literal["up", "down", "both"]
FAULT_DIRECTIONS: tuple[FaultDirection, ...] = ("up", "down", "both")


@dataclass(frozen=True)
class BurstLoss:
    """Gilbert-Elliott burst loss, as Linux netem's ``loss gemodel p r 1-h 1-k``."""

    enter_bad_percent: float
    """p: chance per packet of going from the good state to the bad one, %."""
    leave_bad_percent: float
    """r: chance per packet of going from the bad state back to the good one, %."""
    loss_bad_percent: float = 100.0
    """1-h: chance a packet is lost in the bad state, %."""
    loss_good_percent: float = 0.0
    """1-k: chance a packet is lost in the good state, %."""


@dataclass(frozen=True)
class LinkFault:
    """Faults injected on the links of a flight run, with Linux netem's meanings.

    Applied in netem's order to each datagram that matches ``link``, ``direction``,
    ``agents`` and ``messages``: cut windows, loss (independent, then burst), corruption of
    one bit, duplication, then delay with jitter (each copy its own), except that
    ``reorder_percent`` of the packets skip the delay and so overtake the others.
    """

    link: FaultLink
    """"autopilot": the link between UAV i's node and its autopilot; "shared": the shared
    network that carries the neighbours' telemetry (``--neighbours telemetry``)."""
    direction: FaultDirection = "both"
    """"up": from the guidance node; "down": towards it; "both"."""
    agents: tuple[int, ...] | None = None
    """The agents whose links are affected; None = every agent."""
    messages: tuple[str, ...] | None = None
    """Only datagrams whose first message is one of these types (e.g. ADSB_VEHICLE for
    the ADS-B neighbour data); None = every datagram."""
    loss_percent: float = 0.0
    """Independent loss, %."""
    burst: BurstLoss | None = None
    """Burst loss, or None."""
    delay_ms: float = 0.0
    """Fixed one-way delay, ms of simulated time."""
    jitter_ms: float = 0.0
    """Uniform jitter added to the delay, +- ms (the delay never goes below 0)."""
    duplicate_percent: float = 0.0
    """Packets sent twice, %."""
    reorder_percent: float = 0.0
    """Packets sent at once, ahead of the delayed ones, % (needs a delay)."""
    corrupt_percent: float = 0.0
    """Packets with one random bit flipped, %."""
    cuts_s: tuple[tuple[float, float], ...] = ()
    """Windows [start, end) of simulated time in which every matching packet is lost, s."""


@dataclass(frozen=True)
class LinksConfig:
    """The MAVLink links of the flight runs (``formation sitl``, ``formation run``).

    Every field is optional; None leaves the tool's default (and a command-line flag
    overrides the file).
    """

    base_port: int | None = None
    """UDP port of agent 0 (system id 1); agent i uses base_port + i."""
    signing_key_file: Path | None = None
    """MAVLink 2 signing key file (a relative path is from the mission file's folder)."""
    adsb_rate_hz: float | None = None
    """ADSB_VEHICLE reports per second per other aircraft, Hz."""
    adsb_radius_m: float | None = None
    """Horizontal range of the ADS-B traffic reported, m."""
    adsb_noise_m: float | None = None
    """Standard deviation of the ADS-B horizontal position noise per axis, m."""
    faults: tuple[LinkFault, ...] = ()
    """Faults injected on the links (``links.faults``); none by default."""
    fault_seed: int | None = None
    """Seed of the fault generator (``links.fault_seed``); None draws one per run."""


@dataclass(frozen=True, eq=False)
class Mission:
    """A complete mission: formation, graph, law, design, start and run length."""

    name: str
    """Short name, used for run directories."""
    source: str
    """The file the mission came from."""
    description: str
    """Free text."""
    formation: Formation
    """The desired formation q*."""
    graph: SensingGraph
    """The undirected sensing graph."""
    law: LawParameters
    """Speed, limits, saturation and the scale term of the control law."""
    scale_term: ScaleTermConfig | None
    """Desired edge lengths of the fixed-scale law, or None for free scale."""
    gain_scale: float
    """Factor applied to the designed gains before flight."""
    plan: DirectionPlan
    """The desired direction p, constant or from a route."""
    norm_bound: float
    """Bound on the spectral norm of A in the gain design, 1/s."""
    design_form: DesignForm
    """Which SDP form designs the gains."""
    initial: InitialPoses
    """Starting poses."""
    duration_s: float
    """Length of the run, s."""
    step_s: float
    """Output (and RK4) step, s."""
    integrator: IntegratorName
    """rk4 or ode45."""
    aircraft: AircraftConfig | None
    """Flight-dynamics settings, or None."""
    wind: MissionWind | None
    """Wind, or None for calm air."""
    content_hash: str
    """SHA-256 of the mission's content (not of its formatting)."""
    links: LinksConfig | None = None
    """MAVLink link settings of the flight runs, or None for the tools' defaults."""
    safety: SafetyConfig | None = None
    """The horizontal safety filter (``safety``), or None: off unless the mission enables it."""
    shape_sequence: ShapeSequence | None = None
    """Formations to change to in flight (``shape_sequence``), or None for one formation."""
    member_loss: MemberLossConfig | None = None
    """Reduced gains when a member goes silent (``guidance.member_loss``), or None: off."""
    latency_reference_s: float | None = DEFAULT_LATENCY_REFERENCE_S
    """``guidance.latency_reference_s``: the command latency beyond which each node scales
    its formation term by latency_reference_s / latency (guidance.node); None (null): never."""

    @property
    def agent_count(self) -> int:
        """Number of agents n."""
        return self.formation.agent_count

    def design_hash(self) -> str:
        """SHA-256 of what the gain design depends on: formation, graph, bound, form."""
        payload = {
            "positions_m": self.formation.positions_m.round(12).tolist(),
            "edges": [list(e) for e in self.graph.edges],
            "norm_bound": self.norm_bound,
            "form": self.design_form,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


class _Section:
    """Typed access to one mapping of a mission file, with errors naming file and key."""

    def __init__(self, source: str, path: str, data: Any) -> None:
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            self.fail(path, f"expected a mapping, got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def fail(self, key: str, message: str) -> NoReturn:
        raise MissionError(f"{self.source}: {key}: {message}")

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data and self.data[name] is not None

    def absent(self, name: str) -> bool:
        """True when an optional key is missing or null (it then counts as read)."""
        if self.has(name):
            return False
        self.used.add(name)
        return True

    def raw(self, name: str) -> Any:
        if name not in self.data:
            self.fail(self.key(name), "missing" + self._misspelling_hint(name))
        self.used.add(name)
        return self.data[name]

    def optional_raw(self, name: str) -> Any:
        self.used.add(name)
        return self.data.get(name)

    def section(self, name: str) -> _Section:
        return _Section(self.source, self.key(name), self.raw(name))

    def number(self, name: str, positive: bool = False) -> float:
        return self.to_number(self.key(name), self.raw(name), positive)

    def to_number(self, key: str, value: Any, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"expected a number, got {_quote(value)}")
        if not np.isfinite(value):
            self.fail(key, f"expected a finite number, got {_quote(value)}")
        if positive and value <= 0:
            self.fail(key, f"must be positive, got {_quote(value)}")
        return float(value)

    def integer(self, name: str) -> int:
        value = self.raw(name)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(self.key(name), f"expected an integer, got {_quote(value)}")
        return int(value)

    def text(self, name: str) -> str:
        value = self.raw(name)
        if not isinstance(value, str):
            self.fail(self.key(name), f"expected a string, got {_quote(value)}")
        return value

    def choice(self, name: str, options: tuple[str, ...]) -> str:
        value = self.text(name)
        if value not in options:
            self.fail(self.key(name), f"expected one of {list(options)}, got {_quote(value)}")
        return value

    def boolean(self, name: str) -> bool:
        value = self.raw(name)
        if not isinstance(value, bool):
            self.fail(self.key(name), f"expected true or false, got {_quote(value)}")
        return value

    def matrix(self, name: str, columns: int) -> FloatArray:
        value = self.raw(name)
        key = self.key(name)
        if not isinstance(value, list) or not value:
            self.fail(key, f"expected a non-empty list of [{columns} numbers], got {_quote(value)}")
        rows = []
        for k, row in enumerate(value):
            if not isinstance(row, list) or len(row) != columns:
                self.fail(f"{key}[{k}]", f"expected a list of {columns} numbers, got {_quote(row)}")
            rows.append([self.to_number(f"{key}[{k}]", x) for x in row])
        return np.array(rows, dtype=float)

    def interval(self, name: str) -> tuple[float, float]:
        value = self.raw(name)
        key = self.key(name)
        if not isinstance(value, list) or len(value) != 2:
            self.fail(key, f"expected [low, high], got {_quote(value)}")
        low, high = (self.to_number(key, x) for x in value)
        if not low < high:
            self.fail(key, f"expected low < high, got {_quote(value)}")
        return low, high

    def _misspelling_hint(self, name: str) -> str:
        """Names the keys of this section that look like ``name`` (a misspelling of it)."""
        unknown = [str(k) for k in self.data if k not in self.used and k != name]
        close = difflib.get_close_matches(name, unknown, n=1, cutoff=0.6)
        if close:
            return f" (found unknown key {_quote_text(close[0])!r}: misspelled?)"
        return ""

    def close(self) -> None:
        unknown = sorted((k for k in self.data if k not in self.used), key=str)
        if unknown:
            key = _quote_text(str(unknown[0]))
            close = difflib.get_close_matches(key, sorted(self.used), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}? " if close else ""
            self.fail(self.key(key), f"unknown key ({hint}known: {sorted(self.used)})")


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file; raises MissionError naming the file and the key.

    The file is bounded before it is parsed: at most MAX_MISSION_BYTES, UTF-8 text (a binary
    file is reported as such), and at most MAX_MISSION_NODES values once YAML aliases are
    expanded (an alias bomb is refused before anything walks it). libyaml's parser is used
    when PyYAML was built with it.
    """
    source = str(path)
    try:
        with Path(path).open("rb") as f:
            raw = f.read(MAX_MISSION_BYTES + 1)
    except OSError as err:
        raise MissionError(f"{source}: cannot read the mission file: {err}") from err
    if len(raw) > MAX_MISSION_BYTES:
        raise MissionError(
            f"{source}: larger than {MAX_MISSION_BYTES // 1024} KiB: not a mission file "
            "(a mission of a thousand agents is about 100 KiB)"
        )
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise MissionError(f"{source}: a binary file (NUL byte at offset {nul}), not YAML")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise MissionError(
            f"{source}: not UTF-8 text (byte {err.start} is 0x{raw[err.start]:02x}): "
            "a binary file, not YAML"
        ) from err
    try:
        data = yaml.load(text, Loader=_SAFE_LOADER)
    except yaml.YAMLError as err:
        raise MissionError(f"{source}: not valid YAML: {_quote_text(str(err), 400)}") from err
    nodes = _expanded_node_count(data, MAX_MISSION_NODES)
    if nodes > MAX_MISSION_NODES:
        raise MissionError(
            f"{source}: more than {MAX_MISSION_NODES} values once YAML aliases are expanded "
            "(an alias bomb?): refused"
        )
    return parse_mission(data, source)


def _expanded_node_count(data: Any, limit: int) -> int:
    """How many values ``data`` holds with every alias expanded, counting up to ``limit + 1``.

    Shared objects (what YAML aliases load as) are counted once per reference without being
    walked again, so the count costs time in the unique values, not in the expansion.
    """
    sizes: dict[int, int] = {}

    def size(value: Any) -> int:
        if not isinstance(value, list | dict):
            return 1
        known = sizes.get(id(value))
        if known is not None:
            return known
        sizes[id(value)] = limit + 1  # a cycle counts as too large
        children = value.values() if isinstance(value, dict) else value
        total = 1
        for child in children:
            total += size(child)
            if total > limit:
                break
        sizes[id(value)] = total
        return total

    return size(data)


def _quote_text(text: str, limit: int = QUOTE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, saying how long it was."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


def _quote(value: Any) -> str:
    """A bad value for an error message: its repr, at most QUOTE_CHARS characters of it."""
    if isinstance(value, list | dict) and _expanded_node_count(value, 10_000) > 10_000:
        return f"a {type(value).__name__} of more than 10000 values"
    return _quote_text(repr(value))


def parse_mission(data: Any, source: str) -> Mission:
    """Validate a mission already parsed from YAML (``source`` names it in errors)."""
    root = _Section(source, "", data)
    name = root.text("name")
    description = root.text("description") if root.has("description") else ""
    root.used.add("description")

    formation_section = root.section("formation")
    positions = formation_section.matrix("positions_m", 2)
    formation_section.close()
    pairs = coincident_pairs(positions, 1e-6)
    if pairs:
        i, j = pairs[0]
        root.fail("formation.positions_m", f"agents {i} and {j} have the same position")
    formation = Formation.from_positions(positions)
    n = formation.agent_count

    graph_section = root.section("graph")
    edges_raw = graph_section.raw("edges")
    if not isinstance(edges_raw, list) or not edges_raw:
        root.fail("graph.edges", f"expected a non-empty list of [i, j], got {_quote(edges_raw)}")
    for k, edge in enumerate(edges_raw):
        if (
            not isinstance(edge, list)
            or len(edge) != 2
            or not all(isinstance(a, int) and not isinstance(a, bool) for a in edge)
        ):
            root.fail(
                f"graph.edges[{k}]", f"expected [i, j] with integer indices, got {_quote(edge)}"
            )
    graph_section.close()
    try:
        graph = SensingGraph.from_edges(n, edges_raw)
    except GraphError as err:
        root.fail("graph.edges", str(err))
    if not graph.is_connected():
        root.fail("graph.edges", f"the sensing graph is disconnected: {graph.components()}")

    limits_section = root.section("limits")
    try:
        limits = DubinsLimits(
            v_min_m_s=limits_section.number("v_min_m_s", positive=True),
            v_max_m_s=limits_section.number("v_max_m_s", positive=True),
            omega_max_rad_s=limits_section.number("omega_max_rad_s", positive=True),
        )
    except ValueError as err:
        if isinstance(err, MissionError):
            raise
        root.fail("limits", str(err))
    limits_section.close()

    guidance = root.section("guidance")
    speed = guidance.number("speed_m_s", positive=True)
    if not limits.v_min_m_s <= speed <= limits.v_max_m_s:
        logger.warning(
            "%s: guidance.speed_m_s = %s lies outside [v_min, v_max]; the paper's convergence "
            "conjecture assumes v_min <= c <= v_max",
            source,
            speed,
        )
    has_heading, has_route = guidance.has("heading_deg"), guidance.has("waypoints_m")
    if has_heading == has_route:
        guidance.fail(guidance.key("heading_deg"), "give exactly one of heading_deg or waypoints_m")
    if has_heading:
        heading = guidance.number("heading_deg")
        plan = DirectionPlan.constant(unit_vector(compass_deg_to_enu_yaw_rad(heading)))
        guidance.used.add("waypoints_m")
    else:
        waypoints = guidance.matrix("waypoints_m", 2)
        guidance.used.add("heading_deg")
        try:
            plan = DirectionPlan.route(waypoints)
        except ValueError as err:
            guidance.fail(guidance.key("waypoints_m"), str(err))
    law_name = guidance.choice("law", ("saturated", "unsaturated"))
    gain_scale = guidance.number("gain_scale", positive=True)
    turn_gain = (
        guidance.number("turn_gain_rad_per_m", positive=True)
        if guidance.has("turn_gain_rad_per_m")
        else 1.0
    )
    guidance.used.add("turn_gain_rad_per_m")
    scale_config = _scale_term(guidance, formation, graph)
    orientation = _orientation(guidance)
    _check_route_legs(guidance, plan, limits)
    plan = _corner(guidance, plan, formation, speed, limits, orientation)
    member_loss = _member_loss(guidance)
    latency_reference = _latency_reference(guidance)
    guidance.close()
    law = LawParameters(
        speed_m_s=speed,
        limits=limits,
        scale_term=None if scale_config is None else scale_config.term,
        saturated=law_name == "saturated",
        turn_gain_rad_per_m=turn_gain,
        orientation=orientation,
    )

    design = root.section("design")
    norm_bound = design.number("norm_bound", positive=True)
    form = design.choice("form", DESIGN_FORMS)
    design.close()

    initial = _initial_poses(root.section("initial"), n)

    simulation = root.section("simulation")
    duration = simulation.number("duration_s", positive=True)
    step = simulation.number("step_s", positive=True)
    if step > duration:
        simulation.fail(simulation.key("step_s"), f"step {step} s exceeds duration {duration} s")
    integrator = simulation.choice("integrator", INTEGRATORS)
    simulation.close()

    aircraft = _aircraft(root.section("aircraft"), n) if root.has("aircraft") else None
    root.used.add("aircraft")
    wind = _wind(root.section("wind")) if root.has("wind") else None
    root.used.add("wind")
    links = (
        _links(root.section("links"), source, formation.agent_count) if root.has("links") else None
    )
    root.used.add("links")
    safety = (
        _safety(root.section("safety"), formation, plan, limits) if root.has("safety") else None
    )
    root.used.add("safety")
    if root.has("shape_sequence") and plan.fillet is not None:
        root.fail(
            "shape_sequence",
            "guidance.corner: fillet estimates the reference point from one formation's "
            "offsets; a shape sequence flies its corners with corner: step",
        )
    shapes = (
        _shape_sequence(root.section("shape_sequence"), formation, plan, duration)
        if root.has("shape_sequence")
        else None
    )
    root.used.add("shape_sequence")
    root.close()

    content_hash = hashlib.sha256(
        json.dumps(data, sort_keys=True, default=str).encode("utf-8")
    ).hexdigest()
    return Mission(
        name=name,
        source=source,
        description=description,
        formation=formation,
        graph=graph,
        law=law,
        scale_term=scale_config,
        gain_scale=gain_scale,
        plan=plan,
        norm_bound=norm_bound,
        design_form=form,  # type: ignore[arg-type]
        initial=initial,
        duration_s=duration,
        step_s=step,
        integrator=integrator,  # type: ignore[arg-type]
        aircraft=aircraft,
        wind=wind,
        content_hash=content_hash,
        links=links,
        safety=safety,
        shape_sequence=shapes,
        member_loss=member_loss,
        latency_reference_s=latency_reference,
    )


def _latency_reference(guidance: _Section) -> float | None:
    """``guidance.latency_reference_s``: absent is the default, null turns it off."""
    name = "latency_reference_s"
    if name not in guidance.data:
        return DEFAULT_LATENCY_REFERENCE_S
    if guidance.absent(name):
        return None
    return guidance.number(name, positive=True)


def _member_loss(guidance: _Section) -> MemberLossConfig | None:
    """``guidance.member_loss: {after_s}``: absent or null leaves it off."""
    if guidance.absent("member_loss"):
        return None
    section = guidance.section("member_loss")
    after = section.number("after_s", positive=True)
    section.close()
    return MemberLossConfig(after)


def _scale_term(
    guidance: _Section, formation: Formation, graph: SensingGraph
) -> ScaleTermConfig | None:
    raw = guidance.raw("scale_term")
    if raw is None or raw == "none":
        return None
    section = guidance.section("scale_term")
    shaping = section.choice("shaping", SHAPINGS)
    gain = section.number("gain_per_s", positive=True)
    distances_raw = section.raw("distances_m")
    key = section.key("distances_m")
    if distances_raw == "formation":
        distances = tuple(float(d) for d in formation.edge_lengths_m(graph))
    elif isinstance(distances_raw, int | float) and not isinstance(distances_raw, bool):
        distances = (section.to_number(key, distances_raw, positive=True),) * len(graph.edges)
    elif isinstance(distances_raw, list):
        if len(distances_raw) != len(graph.edges):
            section.fail(
                key,
                f"expected one distance per edge ({len(graph.edges)}), got {len(distances_raw)}",
            )
        distances = tuple(
            section.to_number(f"{key}[{k}]", d, positive=True) for k, d in enumerate(distances_raw)
        )
    else:
        section.fail(
            key,
            f"expected 'formation', one distance or a list per edge, got {_quote(distances_raw)}",
        )
    section.close()
    return ScaleTermConfig(ScaleTerm(shaping, gain), distances)  # type: ignore[arg-type]


def _orientation(guidance: _Section) -> OrientationTerm | None:
    """``guidance.orientation``: hold the formation at R(p) q* (absent: free rotation).

    With it, ``formation.positions_m`` are read in the formation frame: +x along the
    travel direction p, +y to its left (the leader of a V at the largest x). A mission
    flying ``heading_deg`` (or a route leg) with heading psi holds q* rotated from +x to
    psi; for heading_deg 90 (east) the positions are ENU as written.
    """
    if guidance.absent("orientation"):
        return None
    section = guidance.section("orientation")
    gain = section.number("gain_per_s", positive=True)
    section.close()
    return OrientationTerm(gain)


def _corner(
    guidance: _Section,
    plan: DirectionPlan,
    formation: Formation,
    speed_m_s: float,
    limits: DubinsLimits,
    orientation: OrientationTerm | None,
) -> DirectionPlan:
    """``guidance.corner``: ``step`` (default) or ``fillet``, with an optional
    ``corner_turn_rate_rad_s`` (default: RIGID_TURN_MARGIN times the rigid-turn bound) and
    ``corner_ramp_s`` (default FILLET_RAMP_S: the time p's rate ramps at each end).

    A fillet turns p at omega_p along an arc tangent to both legs, the formation's
    reference point estimated by each agent from its own position (guidance.navigation).
    Refused: a fillet without a route or without ``orientation`` (its reference point and
    feed-forward read positions_m in the formation frame), a rate above omega_max or above
    the rate at which the formation can turn rigidly within the speed limits, a rate
    without a fillet, and a leg shorter than its fillets' tangent lengths.
    """
    corner = guidance.choice("corner", CORNERS) if guidance.has("corner") else "step"
    guidance.used.add("corner")
    rate_key = guidance.key("corner_turn_rate_rad_s")
    has_rate = guidance.has("corner_turn_rate_rad_s")
    has_ramp = guidance.has("corner_ramp_s")
    if corner == "step":
        if has_rate or has_ramp:
            name = "corner_turn_rate_rad_s" if has_rate else "corner_ramp_s"
            guidance.fail(guidance.key(name), f"{name} needs corner: fillet")
        guidance.used.update(("corner_turn_rate_rad_s", "corner_ramp_s"))
        return plan
    if plan.waypoints_m is None:
        guidance.fail(guidance.key("corner"), "a fillet needs a route (waypoints_m)")
    if orientation is None:
        guidance.fail(
            guidance.key("corner"),
            "a fillet needs guidance.orientation: the reference point and the rigid turn "
            "read formation.positions_m in the formation frame (+x along p)",
        )
    offsets = formation.positions_m - formation.positions_m.mean(axis=0)
    bound = rigid_turn_rate_bound_rad_s(
        offsets, speed_m_s, limits.v_min_m_s, limits.v_max_m_s, limits.omega_max_rad_s
    )
    if not bound > 0:
        guidance.fail(
            guidance.key("corner"),
            "no rigid turn is possible: guidance.speed_m_s must lie strictly inside "
            "(v_min_m_s, v_max_m_s)",
        )
    if has_rate:
        rate = guidance.number("corner_turn_rate_rad_s", positive=True)
        if rate > limits.omega_max_rad_s:
            guidance.fail(
                rate_key,
                f"{rate:g} rad/s exceeds limits.omega_max_rad_s ({limits.omega_max_rad_s:g})",
            )
        if rate > bound:
            r_max = float(np.max(np.linalg.norm(offsets, axis=1)))
            guidance.fail(
                rate_key,
                f"{rate:g} rad/s exceeds {bound:.4g} rad/s, the fastest rigid turn of this "
                f"formation (min(c - v_min, v_max - c) / {r_max:.1f} m, its largest distance "
                "from its centroid): the inner aircraft would need less than v_min or the "
                "outer ones more than v_max",
            )
    else:
        rate = RIGID_TURN_MARGIN * bound
        guidance.used.add("corner_turn_rate_rad_s")
    ramp = FILLET_RAMP_S
    if has_ramp:
        ramp = guidance.number("corner_ramp_s")
        if ramp < 0:
            guidance.fail(guidance.key("corner_ramp_s"), f"must be >= 0, got {ramp:g}")
    guidance.used.add("corner_ramp_s")
    try:
        return plan.with_fillet(CornerFillet(rate, speed_m_s, offsets, ramp))
    except RouteError as err:
        guidance.fail(guidance.key("waypoints_m"), f"{err} (guidance.corner: fillet)")


def _check_route_legs(guidance: _Section, plan: DirectionPlan, limits: DubinsLimits) -> None:
    """Every leg of a route must hold the turns at its ends at the minimum turn radius.

    A turn by theta at a corner, flown as an arc of radius R_min = v_min / omega_max
    tangent to both legs, starts R_min tan(theta / 2) before the corner and ends as far
    after it; a leg shorter than the turns at its two ends cannot be flown (a reversal,
    theta = 180 deg, never can).
    """
    waypoints = plan.waypoints_m
    if waypoints is None:
        return
    directions = plan.leg_directions()
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    cosines = np.clip(np.sum(directions[:-1] * directions[1:], axis=1), -1.0, 1.0)
    turns = np.arccos(cosines)  # (legs - 1,) turn at each inner waypoint, rad
    radius = limits.min_turn_radius_m
    with np.errstate(divide="ignore"):
        reach = np.where(turns < np.pi - 1e-9, radius * np.tan(0.5 * turns), np.inf)
    needed = np.zeros(len(lengths))
    needed[:-1] += reach
    needed[1:] += reach
    for leg in range(len(lengths)):
        if lengths[leg] < needed[leg]:
            guidance.fail(
                f"{guidance.key('waypoints_m')}: leg {leg} (waypoints {leg} -> {leg + 1})",
                f"{lengths[leg]:.1f} m long, shorter than the {needed[leg]:.1f} m its corner "
                f"turns take at the minimum turn radius {radius:.1f} m "
                "(limits.v_min_m_s / limits.omega_max_rad_s)",
            )


def _shape_sequence(
    section: _Section, formation: Formation, plan: DirectionPlan, duration_s: float
) -> ShapeSequence:
    """``shape_sequence``: {transition_s, stages: [{name, positions_m, start}, ...]}.

    Stage 0 is ``formation`` (named "initial"); each listed stage gives its positions in
    the formation frame and ``start: {time_s: t}`` (own clock) or ``{waypoint: k}`` (on
    taking the leg from waypoint k). Refused at load: a stage every UAV can never reach
    (a time at or after the end of the run, or not after the previous time start; a
    waypoint that is not an inner waypoint of the route, or not after the previous one),
    a stage with another number of agents, coincident agents, or a collinear formation
    (no gain can be designed for it). The gains themselves are designed, per stage, by
    :func:`guidance.shape_flight.sequence_law` before the flight.
    """
    transition = section.number("transition_s", positive=True)
    raw = section.raw("stages")
    key = section.key("stages")
    if not isinstance(raw, list) or not raw:
        section.fail(key, f"expected a non-empty list of stages, got {_quote(raw)}")
    section.close()
    stages = [ShapeStage("initial", formation, 0.0)]
    last_time, last_waypoint = 0.0, 0
    n = formation.agent_count
    for k, entry in enumerate(raw):
        stage = _Section(section.source, f"{key}[{k}]", entry)
        name = stage.text("name")
        where = f"{stage.path} ({name!r})"
        positions = stage.matrix("positions_m", 2)
        if positions.shape[0] != n:
            stage.fail(
                f"{where}.positions_m",
                f"expected {n} positions (one per agent), got {positions.shape[0]}",
            )
        try:
            shape = Formation.from_positions(positions)
        except ValueError as err:
            stage.fail(f"{where}.positions_m", str(err))
        if shape.is_collinear():
            stage.fail(
                f"{where}.positions_m",
                "a collinear formation: no gain can be designed for it (Theorem 1 needs a "
                "kernel of dimension 4)",
            )
        start = stage.section("start")
        has_time, has_waypoint = start.has("time_s"), start.has("waypoint")
        if has_time == has_waypoint:
            start.fail(f"{where}.start", "give exactly one of time_s or waypoint")
        start_time: float | None = None
        start_waypoint: int | None = None
        if has_time:
            start_time = start.number("time_s", positive=True)
            start.used.add("waypoint")
            if start_time <= last_time:
                start.fail(
                    f"{where}.start.time_s",
                    f"{start_time:g} s is not after the previous stage's start "
                    f"({last_time:g} s): stages start in order",
                )
            if start_time >= duration_s:
                start.fail(
                    f"{where}.start.time_s",
                    f"{start_time:g} s: no UAV's clock reaches it before the run ends "
                    f"(simulation.duration_s = {duration_s:g} s)",
                )
            last_time = start_time
        else:
            start_waypoint = start.integer("waypoint")
            start.used.add("time_s")
            inner = plan.leg_count - 1
            if plan.waypoints_m is None or not 1 <= start_waypoint <= inner:
                reachable = (
                    "the mission has no route"
                    if plan.waypoints_m is None
                    else f"the route's inner waypoints are 1..{inner}"
                )
                start.fail(
                    f"{where}.start.waypoint",
                    f"waypoint {start_waypoint} is never reached by any UAV ({reachable})",
                )
            if start_waypoint <= last_waypoint:
                start.fail(
                    f"{where}.start.waypoint",
                    f"waypoint {start_waypoint} is not after the previous stage's "
                    f"({last_waypoint}): stages start in order",
                )
            last_waypoint = start_waypoint
        start.close()
        stage.close()
        stages.append(ShapeStage(name, shape, start_time, start_waypoint))
    return ShapeSequence(tuple(stages), transition)


def _initial_poses(section: _Section, n: int) -> InitialPoses:
    has_poses, has_random = section.has("poses"), section.has("random")
    if has_poses == has_random:
        section.fail(section.key("poses"), "give exactly one of poses or random")
    if has_poses:
        rows = section.matrix("poses", 3)
        section.used.add("random")
        section.close()
        if rows.shape[0] != n:
            section.fail(
                section.key("poses"), f"expected {n} poses (one per agent), got {rows.shape[0]}"
            )
        poses = np.column_stack([rows[:, :2], compass_deg_to_enu_yaw_rad(rows[:, 2])])
        pairs = coincident_pairs(poses[:, :2], 1e-6)
        if pairs:
            section.fail(section.key("poses"), f"agents {pairs[0]} start at the same position")
        return InitialPoses(poses, None)
    random = section.section("random")
    section.used.add("poses")
    section.close()
    seed = random.integer("seed")
    east = random.interval("east_m")
    north = random.interval("north_m")
    heading = random.interval("heading_deg")
    random.close()
    rng = np.random.default_rng(seed)
    positions = np.column_stack([rng.uniform(*east, size=n), rng.uniform(*north, size=n)])
    yaw = compass_deg_to_enu_yaw_rad(rng.uniform(*heading, size=n))
    return InitialPoses(np.column_stack([positions, yaw]), seed)


def _aircraft(section: _Section, n: int) -> AircraftConfig:
    model = section.text("model")
    altitude = section.number("altitude_msl_m")
    layers = _altitude_layers(section, n, altitude)
    origin = section.section("origin")
    latitude = origin.number("latitude_deg")
    longitude = origin.number("longitude_deg")
    if not -90.0 < latitude < 90.0:
        origin.fail(origin.key("latitude_deg"), f"must lie in (-90, 90), got {latitude}")
    if not -180.0 <= longitude <= 180.0:
        origin.fail(origin.key("longitude_deg"), f"must lie in [-180, 180], got {longitude}")
    origin.close()
    section.close()
    return AircraftConfig(
        model, altitude, GeodeticOrigin(np.deg2rad(latitude), np.deg2rad(longitude), 0.0), layers
    )


def _altitude_layers(section: _Section, n: int, base_msl_m: float) -> tuple[float, ...] | None:
    """``aircraft.altitude_layers_m``: ``{spacing_m: s}`` puts agent i at altitude_msl_m +
    i s; a list gives each agent's altitude above mean sea level, agent order."""
    if section.absent("altitude_layers_m"):
        return None
    raw = section.raw("altitude_layers_m")
    key = section.key("altitude_layers_m")
    if isinstance(raw, dict):
        layers = section.section("altitude_layers_m")
        spacing = layers.number("spacing_m", positive=True)
        layers.close()
        return tuple(base_msl_m + i * spacing for i in range(n))
    if not isinstance(raw, list):
        section.fail(
            key, f"expected {{spacing_m: s}} or a list of {n} altitudes (m MSL), got {_quote(raw)}"
        )
    if len(raw) != n:
        section.fail(key, f"expected one altitude per agent ({n}), got {len(raw)}")
    return tuple(section.to_number(f"{key}[{k}]", a) for k, a in enumerate(raw))


def _wind(section: _Section) -> MissionWind:
    north = section.number("north_m_s")
    east = section.number("east_m_s")
    down = section.number("down_m_s")
    turbulence = None
    if section.has("turbulence"):
        t = section.section("turbulence")
        severity = t.integer("severity")
        if not 0 <= severity <= 7:
            t.fail(t.key("severity"), f"expected 0..7, got {severity}")
        turbulence = MissionTurbulence(severity, t.number("windspeed_20ft_m_s"))
        t.close()
    else:
        section.used.add("turbulence")
    section.close()
    return MissionWind(north, east, down, turbulence)


def _links(section: _Section, source: str, agent_count: int) -> LinksConfig:
    base_port = None
    if section.has("base_port"):
        base_port = section.integer("base_port")
        if not 1024 <= base_port <= 65536 - agent_count:
            section.fail(
                section.key("base_port"),
                f"expected 1024..{65536 - agent_count} (one port per agent), got {base_port}",
            )
    key_file = None
    if section.has("signing_key_file"):
        key_file = Path(section.text("signing_key_file")).expanduser()
        if not key_file.is_absolute():
            key_file = Path(source).parent / key_file
    rate = section.number("adsb_rate_hz", positive=True) if section.has("adsb_rate_hz") else None
    radius = section.number("adsb_radius_m") if section.has("adsb_radius_m") else None
    noise = section.number("adsb_noise_m") if section.has("adsb_noise_m") else None
    for name, value in (("adsb_radius_m", radius), ("adsb_noise_m", noise)):
        if value is not None and value < 0:
            section.fail(section.key(name), f"must be >= 0, got {value}")
    faults: tuple[LinkFault, ...] = ()
    if section.has("faults"):
        entries = section.raw("faults")
        if not isinstance(entries, list):
            section.fail(section.key("faults"), f"expected a list of faults, got {_quote(entries)}")
        faults = tuple(
            _link_fault(_Section(source, f"{section.key('faults')}[{k}]", entry), agent_count)
            for k, entry in enumerate(entries)
        )
    fault_seed = section.integer("fault_seed") if section.has("fault_seed") else None
    for name in (
        "base_port",
        "signing_key_file",
        "adsb_rate_hz",
        "adsb_radius_m",
        "adsb_noise_m",
        "faults",
        "fault_seed",
    ):
        section.used.add(name)
    section.close()
    return LinksConfig(base_port, key_file, rate, radius, noise, faults, fault_seed)


def _percent(section: _Section, name: str, default: float = 0.0) -> float:
    if section.absent(name):
        return default
    value = section.number(name)
    if not 0.0 <= value <= 100.0:
        section.fail(section.key(name), f"expected a percentage in [0, 100], got {value:g}")
    return value


def _non_negative(section: _Section, name: str) -> float:
    if section.absent(name):
        return 0.0
    value = section.number(name)
    if value < 0:
        section.fail(section.key(name), f"must be >= 0, got {value:g}")
    return value


def _link_fault(section: _Section, agent_count: int) -> LinkFault:
    """One entry of ``links.faults``."""
    link = section.choice("link", FAULT_LINKS)
    direction = (
        section.choice("direction", FAULT_DIRECTIONS) if section.has("direction") else "both"
    )
    section.used.add("direction")
    agents: tuple[int, ...] | None = None
    if section.has("agents"):
        raw = section.raw("agents")
        if not isinstance(raw, list) or not raw:
            section.fail(
                section.key("agents"), f"expected a list of agent indices, got {_quote(raw)}"
            )
        for a in raw:
            if isinstance(a, bool) or not isinstance(a, int) or not 0 <= a < agent_count:
                section.fail(
                    section.key("agents"),
                    f"agent {_quote(a)} is not one of the mission's 0..{agent_count - 1}",
                )
        agents = tuple(int(a) for a in raw)
    section.used.add("agents")
    messages: tuple[str, ...] | None = None
    if section.has("messages"):
        raw = section.raw("messages")
        if not isinstance(raw, list) or not raw or not all(isinstance(m, str) for m in raw):
            section.fail(
                section.key("messages"), f"expected a list of message names, got {_quote(raw)}"
            )
        messages = tuple(m.upper() for m in raw)
    section.used.add("messages")
    burst = None
    if section.has("burst"):
        b = section.section("burst")
        burst = BurstLoss(
            enter_bad_percent=_percent(b, "enter_bad_percent"),
            leave_bad_percent=_percent(b, "leave_bad_percent"),
            loss_bad_percent=_percent(b, "loss_bad_percent", 100.0),
            loss_good_percent=_percent(b, "loss_good_percent"),
        )
        if burst.leave_bad_percent == 0 and burst.enter_bad_percent > 0:
            b.fail(b.key("leave_bad_percent"), "0 never leaves the bad state: the link would die")
        b.close()
    section.used.add("burst")
    cuts: list[tuple[float, float]] = []
    if section.has("cuts_s"):
        raw = section.raw("cuts_s")
        if not isinstance(raw, list):
            section.fail(
                section.key("cuts_s"), f"expected a list of [start, end], got {_quote(raw)}"
            )
        for k, window in enumerate(raw):
            key = f"{section.key('cuts_s')}[{k}]"
            if not isinstance(window, list) or len(window) != 2:
                section.fail(key, f"expected [start_s, end_s], got {_quote(window)}")
            start, end = (section.to_number(key, x) for x in window)
            if start < 0 or not start < end:
                section.fail(key, f"expected 0 <= start < end, got {_quote(window)}")
            cuts.append((start, end))
    section.used.add("cuts_s")
    fault = LinkFault(
        link=link,  # type: ignore[arg-type]
        direction=direction,  # type: ignore[arg-type]
        agents=agents,
        messages=messages,
        loss_percent=_percent(section, "loss_percent"),
        burst=burst,
        delay_ms=_non_negative(section, "delay_ms"),
        jitter_ms=_non_negative(section, "jitter_ms"),
        duplicate_percent=_percent(section, "duplicate_percent"),
        reorder_percent=_percent(section, "reorder_percent"),
        corrupt_percent=_percent(section, "corrupt_percent"),
        cuts_s=tuple(cuts),
    )
    section.close()
    return fault


def _safety(
    section: _Section, formation: Formation, plan: DirectionPlan, limits: DubinsLimits
) -> SafetyConfig:
    """``safety: {distance_m, gamma_per_s, barrier, lookahead_m}``: the filter must leave the
    desired formation itself admissible, or it would fight the law for ever."""
    distance = section.number("distance_m", positive=True)
    gamma = section.number("gamma_per_s", positive=True)
    barrier = section.choice("barrier", BARRIERS) if section.has("barrier") else BARRIERS[0]
    if barrier == "lookahead":
        lookahead: float | None = section.number("lookahead_m", positive=True)
    elif section.has("lookahead_m"):
        section.fail(
            section.key("lookahead_m"),
            f"is the lookahead barrier's look-ahead; barrier {barrier} has none",
        )
    else:
        lookahead = None
    section.close()
    config = SafetyConfig(distance, gamma, barrier, lookahead)
    q = formation.positions_m
    n = q.shape[0]
    gaps = np.linalg.norm(q[None, :, :] - q[:, None, :], axis=-1)[~np.eye(n, dtype=bool)]
    closest = float(np.min(gaps))
    needed = config.formation_clearance_m(limits)
    if needed >= closest:
        margin = (
            ""
            if needed == distance
            else f" plus the {config.barrier} barrier's margin at equal headings, "
            f"{needed - distance:.1f} m,"
        )
        section.fail(
            section.key("distance_m"),
            f"{distance} m{margin} is not less than the formation's smallest distance between "
            f"two aircraft, {closest:.1f} m: the filter would keep the formation from forming",
        )
    if lookahead is None:
        return config
    # In formation, flying along each leg's p, every look-ahead point must clear D + l.
    for direction in plan.leg_directions():
        ahead = q[:, None, :] + lookahead * np.asarray(direction)[None, None, :]
        clearance = np.linalg.norm(q[None, :, :] - ahead, axis=-1)
        clearance[np.eye(n, dtype=bool)] = np.inf
        i, j = np.unravel_index(int(np.argmin(clearance)), clearance.shape)
        if clearance[i, j] < config.barrier_radius_m:
            section.fail(
                section.key("lookahead_m"),
                f"in the desired formation agent {int(j)} is {clearance[i, j]:.1f} m from "
                f"agent {int(i)}'s look-ahead point, less than distance_m + lookahead_m = "
                f"{config.barrier_radius_m:.1f} m: reduce lookahead_m or distance_m",
            )
    return config


def formation_law(mission: Mission, design: GainDesign) -> FormationLaw:
    """The mission's law with its designed gains times the mission's gain scale."""
    distances = (
        None if mission.scale_term is None else np.array(mission.scale_term.edge_distances_m)
    )
    formation_m = None if mission.law.orientation is None else mission.formation.positions_m
    return FormationLaw(
        design.gains.scaled(mission.gain_scale), mission.law, distances, formation_m
    )


def stage_mission(mission: Mission, stage: int) -> Mission:
    """``mission`` with stage ``stage``'s formation of its shape_sequence (for that
    stage's gain design, law and metrics), without the sequence."""
    if mission.shape_sequence is None:
        raise ValueError(f"{mission.source}: the mission has no shape_sequence")
    return dataclasses.replace(
        mission, formation=mission.shape_sequence.stages[stage].formation, shape_sequence=None
    )


def sequence_law(mission: Mission, designs: tuple[GainDesign, ...]) -> SequenceLaw:
    """The vectorised law of the mission's shape_sequence, stage s with ``designs[s]``."""
    if mission.shape_sequence is None:
        raise ValueError(f"{mission.source}: the mission has no shape_sequence")
    if len(designs) != mission.shape_sequence.stage_count:
        raise ValueError(f"{len(designs)} designs for {mission.shape_sequence.stage_count} stages")
    laws = tuple(formation_law(stage_mission(mission, s), d) for s, d in enumerate(designs))
    return SequenceLaw(laws, mission.shape_sequence)


def refuse_shape_sequence(mission: Mission, tool: str) -> None:
    """MissionError if ``mission`` changes shape in flight: ``tool`` flies one formation."""
    if mission.shape_sequence is not None:
        raise MissionError(
            f"{mission.source}: shape_sequence: {tool} flies one formation; fly a shape "
            "sequence with formation run (JSBSim over MAVLink) or on the unicycle with "
            "guidance.shape_flight.simulate_sequence (benchmarks/study_oriented.py)"
        )

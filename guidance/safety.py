"""A horizontal safety filter on the command (v, omega): a control-barrier-function QP.

Each UAV, on its own and from what it measures (the relative position and ground velocity of
every aircraft it hears, graph neighbour or not), replaces the command (v0, omega0) of (21) by
the closest command (v, omega) within the Dubins limits (15) that keeps a barrier function of
each pair non-negative. The same functions run on board (:class:`guidance.node.GuidanceNode`)
and in the batched unicycle simulator (:func:`guidance.simulator.simulate_batch`). Three
barriers are offered (``SafetyConfig.barrier``).

**turning_circle (the default): cooperative, always feasible.** The backup manoeuvre of every
UAV is the same: a right turn at omega_max and v_min, on a circle of the minimum radius
R = v_min / omega_max about c_i = q_i + R r_i (r_i the unit vector to the right of the
heading; dc_i/dt = (v + R omega) h_i, zero in the backup). With every pair in its backup the
centres stand still and the heading difference is constant, so the pair keeps

    |q_j - q_i|  >=  |c_i - c_j| - R |r_i - r_j|      at every instant, and the barrier

    H_ij = |c_i - c_j| - R s_ij - D,   s_ij = sqrt(|r_i - r_j|^2 + eps^2) >= |r_i - r_j|,

(smoothed by eps = TURN_SMOOTHING at equal headings) gives H_ij >= 0 => separation >= D. Its
derivative splits into one term per UAV, linear in that UAV's (v, omega); in its own frame
(x forward, y left), with the other's relative position (x, y), relative heading phi,
u = (c_i - c_j) / |c_i - c_j|:

    L_i(v, omega) = u_x v + R (u_x + sin(phi) / s) omega.

Each UAV takes its half: L_i(v, omega) >= L_i(backup) - (gamma / 2) H_ij, which the backup
meets whenever H_ij >= 0, whatever the number of aircraft. Guaranteed (Dubins unicycle
(14)-(15), continuous time, exact measurements, every aircraft heard running this filter
with the same limits): if H_ij >= 0 for every pair at the start, the QP is feasible at every
instant and every separation stays >= D. Not guaranteed: traffic that does not run the
filter (its half is assumed); an H_ij < 0 (after a sampling or modelling error) is pushed
back at rate gamma, and the QP may then be infeasible (the safest command is flown, below).
The other's heading is the direction of its ground velocity (its speed does not enter).

**course: cooperative, for a formation that shares its course p.** The backup of every UAV
is a turn onto the formation's course p (the direction every node knows from the mission) at
v_min: at omega_max, then closing on p at the rate k A of the angle A left over the last
COURSE_CAPTURE_RAD (k = omega_max / COURSE_CAPTURE_RAD), then along p (:func:`course_backup`).
Once both are on p their relative position stays constant, so the pair keeps

    H_ij = min over tau >= 0 of |q_j(tau) - q_i(tau)| - D - COURSE_MARGIN_M

along the two backups (tau up to the longer turn and the capture; the search is numerical,
see :func:`_course_constraints`). The backup is a time-invariant feedback, so under the
joint backup H_ij can only grow (it is the least distance over what is left of it), and by
the envelope theorem its derivative splits into one term per UAV, each linear in that UAV's
(v, omega), taken at the time of the closest approach tau*: L_i(v, omega) = -u . (v h_i +
omega dq_i(tau*)/dtheta_i), with u the unit vector from i to j at tau* and
dq_i(tau*)/dtheta_i = sigma v_min / omega_0 (e^{i theta_i(tau*)} - e^{i theta_i}), omega_0
the backup's rate at the start (a change of heading is a shift in time along the backup).
Each UAV takes its half as for the turning circles, and its backup meets it whenever
H_ij >= 0. Side by side on p the barrier is the distance less D and the 3 m margin, where
the turning circles need D + R eps: it credits the formation's common course, which the
turning circles do not. The capture makes the heading count at first order on course
(v_min / k per radian, 48 m for J3Cub): with a max-rate turn to the end, the lateral shift
of a turn of delta is R (1 - cos delta), second order, so two aircraft side by side could
close with no first-order term for the filter to act on, and a free-scale formation pressed
them together and held them infeasible below D (docs/safety.md).

The way of the backup's turn is latched (:func:`course_turn_signs`): the shorter way flips
where a heading crosses the one opposite p, and H_ij jumps there (the law may turn an
aircraft through it), so each aircraft keeps its way, turning the long way if need be, and
returns to the shorter one only when that leaves its least barrier non-negative (or no lower
than it is), or at once past COURSE_LONGEST_TURN_RAD. Every node runs the same latch on the
aircraft it hears, so nodes that hear the same aircraft infer the same ways without talking.

Argued as the turning circles are (Dubins unicycle, continuous time, exact measurements,
every aircraft heard flying the same p with the same limits), up to the numerical search of
tau* (its halves' sum along the joint backup is checked to -0.02 m/s in the tests); measured
in docs/safety.md. Not guaranteed: at a corner of a route, where p changes and every backup
with it; traffic that does not fly the formation's course; a forced change of way (past
COURSE_LONGEST_TURN_RAD, or two aircraft changing at once: each checks its change against
the others' ways as latched); the discrete decisions (COURSE_MARGIN_M covers one of 0.1 s).
No lead states (``EntryRates`` need the turning circles).

**Entering the backup at finite rates (the node, on an aircraft).** An aircraft cannot jump
to (v_min, -omega_max): J3Cub's autopilot rolls in at 20 degrees/s (1.75 s to the bank
limit) and slows at 0.6 m/s^2 (23 s from v_max to v_min), and its centre moves meanwhile.
With ``EntryRates`` (NodeConfig.safety_entry, set from the mission's aircraft envelope) each
aircraft also stands for its *lead state* (:func:`backup_lead`: the position and heading
whose instant backup flies the circle that the rate-limited entry ends on, from the measured
speed and turn rate), and the filter keeps both barriers, of the states as measured and of
the lead states. Not a guarantee (the transient of the entry is not bounded, and the
autopilot's response is taken at its limits); measured on JSBSim in docs/safety.md.

**lookahead: non-cooperative, not always feasible.** The Robotarium's unicycle barrier
certificate: a point a_i = q_i + l h_i a look-ahead l ahead of the UAV moves as
da_i/dt = v h_i + l omega h_perp_i, linear in both inputs. For each other aircraft j at q_j
with ground velocity w_j,

    B_ij = |q_j - a_i|^2 - (D + l)^2,
    dB_ij/dt = 2 (q_j - a_i) . (w_j - v h_i - l omega h_perp_i)  >=  -gamma B_ij,

a constraint linear in (v, omega). B_ij >= 0 implies |q_j - q_i| >= |q_j - a_i| - l >= D.
In the UAV's own frame, with d = q_j - q_i - [l, 0]:

    2 d_x v + 2 l d_y omega  <=  2 d . w_j + gamma B_ij.

The other's measured ground velocity is dq_j/dt, so no assumption on its future manoeuvres
enters (it need not run the filter), and each UAV takes the whole constraint. But
v >= v_min > 0 (a fixed-wing cannot stop) and the turn acts only through the lever
l omega_max, so an encounter can leave no feasible command: a head-on approach at v_min is
the typical one (on the line of approach the turn rate drops out of the constraint).

**The QP**  min ((v - v0) / (v_max - v_min))^2 + ((omega - omega0) / (2 omega_max))^2  subject
to the constraints and v_min <= v <= v_max, |omega| <= omega_max has two variables; it is
solved in closed form by enumerating its candidate optima (the unconstrained one, the
projection on each constraint's line, the intersection of each pair of lines, box edges
included) and keeping the feasible one of least cost. No solver, no scipy: the node on a
companion computer runs it with numpy alone. When no command meets every constraint, the
filter returns the *safest* one: on a grid of the Dubins box, the command of least violation
(the sum of the squared scaled distances beyond each constraint), ties broken towards a
right turn (the rules of the air) and then towards the nominal command. With the turning
circles the candidates are the grid and the barrier's backup, and only those that do no
worse than the backup on any broken constraint (not with the course barrier, where that rule
let more flights below D than the least violation alone): each UAV's half is
built so that its backup meets it at the backup's own value, so a pair whose two UAVs are
both in this fallback keeps its barrier where it is (in continuous time), and one whose
other UAV meets its half has dH/dt >= -gamma H / 2. It is reported as infeasible (the node
logs it with agent and time), never NaN.

Not guaranteed by either barrier: discrete decisions and report latency (the node decides at
its rate and predicts the other's position along its reported velocity; a margin in D covers
the distance flown in one period); the flight-dynamics model (the autopilot follows
(v, omega) with a lag: on JSBSim the separation is measured, not guaranteed); wind (own motion
is taken along the heading, the other's along its ground velocity); altitude (the filter is
horizontal: aircraft on altitude layers are still separated by it).

Units: m, m/s, rad/s; own frame x forward, y left; omega positive counter-clockwise (ENU).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.control_laws import DubinsLimits
from guidance.errors import check_shape

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

SELECTED_CONSTRAINTS = 3
"""The batched solver first tries the most violated constraints only, then checks the rest."""
FEASIBILITY_TOLERANCE = 1e-9
"""Slack below which a constraint counts as violated, in the scaled units of the QP."""
LEAD_QUADRATURE = 64
"""Midpoint-rule points over an aircraft's entry into the backup turn (backup_lead)."""
COURSE_SAMPLES = 32
"""Points of the course barrier's coarse search over [0, pi / omega_max] (more, at the same
spacing, over a longer horizon: a latched backup turns up to COURSE_LONGEST_TURN_RAD)."""
COURSE_CAPTURE_RAD = 0.3
"""The angle to the course below which the course backup turns at k A (k = omega_max / this):
its sensitivity to the heading on course is v_min / k (48 m/rad for J3Cub), so a turn shows in
dH/dt at once (a max-rate turn's does not: R (1 - cos), second order)."""
COURSE_CAPTURE_SPANS = 8.0
"""Time constants 1 / k of the capture within the course barrier's search horizon."""
COURSE_SERIES_TERMS = 7
"""Terms of the capture's displacement series: the rest is below v_min / k A_s^8 / (8! 8), 1e-8 m
for J3Cub."""
COURSE_LONGEST_TURN_RAD = 1.5 * np.pi
"""The longest turn a latched course backup keeps (:func:`course_turn_signs`): beyond it the
backup takes the shorter way at once."""
COURSE_REFINE = 9
"""Points of its fine search between the two coarse neighbours of the closest one."""
COURSE_MARGIN_M = 3.0
"""Kept beyond D by the course barrier, m: what one decision can lose before the filter sees
it, and what a formation pressing two aircraft together holds them below it. One decision of
0.1 s with a max-rate backup, whose turn drops out of dH/dt on course, lost up to 0.5 m; a
free-scale triangle settling at 32 m spacing sat at H = -0.6 m, infeasible, with 1 m of margin
(with 1 m, 1.1 % of the unicycle triangle's flights went below D, none closer than 29.2 m)."""
FALLBACK_GRID = (15, 61)
"""Points on the (v, omega) box searched for the safest command when the QP is infeasible."""


class SafetyConfigError(ValueError):
    """A safety-filter setting is out of range."""


BARRIERS = ("turning_circle", "course", "lookahead")
"""The barriers of the filter: cooperative turning circles (default), cooperative turns onto
the formation's course, or a look-ahead point."""
TURN_SMOOTHING = 0.1
"""eps of the turning-circle barrier's s_ij = sqrt(|r_i - r_j|^2 + eps^2): R eps of margin at
equal headings (16 m for J3Cub) against a kink that the integration cannot follow (0.05 let
2 % of the bench's flights below D, 0.1 none)."""


@dataclass(frozen=True)
class SafetyConfig:
    """The horizontal safety filter's settings (mission key ``safety``)."""

    distance_m: float
    """Safety distance D: the horizontal separation to keep from every aircraft heard, m."""
    gamma_per_s: float
    """Class-K rate gamma of dH/dt >= -gamma H, 1/s (larger: the filter acts later, harder)."""
    barrier: str = "turning_circle"
    """One of BARRIERS (module docstring)."""
    lookahead_m: float | None = None
    """Look-ahead l of the lookahead barrier's point a_i = q_i + l h_i, m; only with it."""

    def __post_init__(self) -> None:
        if self.barrier not in BARRIERS:
            raise SafetyConfigError(
                f"safety.barrier must be one of {', '.join(BARRIERS)}, got {self.barrier!r}"
            )
        if (self.barrier == "lookahead") != (self.lookahead_m is not None):
            raise SafetyConfigError(
                "safety.lookahead_m is the lookahead barrier's look-ahead: give it with "
                f"barrier lookahead and only then (barrier {self.barrier}, lookahead_m "
                f"{self.lookahead_m})"
            )
        for name in ("distance_m", "gamma_per_s", "lookahead_m"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise SafetyConfigError(f"safety.{name} must be positive and finite, got {value}")

    @property
    def barrier_radius_m(self) -> float:
        """D + l: the radius the look-ahead point keeps from the other aircraft, m."""
        if self.lookahead_m is None:
            raise SafetyConfigError("barrier_radius_m is the lookahead barrier's")
        return self.distance_m + self.lookahead_m

    def formation_clearance_m(self, limits: DubinsLimits) -> float:
        """The distance two aircraft flying the same heading need for a non-negative barrier,
        m: D + R eps for turning circles (the look-ahead's needs the geometry: mission.py)."""
        if self.barrier == "turning_circle":
            return self.distance_m + turn_radius_m(limits) * TURN_SMOOTHING
        if self.barrier == "course":
            return self.distance_m + COURSE_MARGIN_M  # on course its backup flies straight
        return self.distance_m


@dataclass(frozen=True)
class FilteredCommand:
    """The outcome of the filter for one UAV."""

    speed_m_s: float
    """Filtered v, m/s."""
    omega_enu_rad_s: float
    """Filtered omega, rad/s (ENU sense)."""
    modified: bool
    """True when the nominal command violated a constraint and was changed."""
    feasible: bool
    """False when no command met every constraint (the safest command was returned)."""
    min_barrier: float
    """Smallest barrier value over the aircraft heard (inf with none): m for turning circles,
    m^2 for the look-ahead."""


@dataclass(frozen=True)
class EntryRates:
    """How fast an aircraft can enter the backup turn (its autopilot's rate limits); None in
    a SafetyConfig's user means an aircraft that flies (v, omega) at once (the unicycle)."""

    acceleration_m_s2: float
    """Largest rate of change of airspeed, m/s^2 (the speed falls to v_min at this rate)."""
    turn_acceleration_rad_s2: float
    """Largest rate of change of turn rate, rad/s^2 (omega_max over the time to roll from
    wings level to the bank limit)."""

    def __post_init__(self) -> None:
        for name in ("acceleration_m_s2", "turn_acceleration_rad_s2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise SafetyConfigError(f"{name} must be positive and finite, got {value}")


def backup_lead(
    speed_m_s: ArrayLike, omega_enu_rad_s: ArrayLike, limits: DubinsLimits, rates: EntryRates
) -> tuple[FloatArray, FloatArray]:
    """Where the backup turn of an aircraft that enters it at finite rates really lies.

    An aircraft at speed v and turn rate omega that starts the backup now rolls into the
    right turn at ``rates.turn_acceleration_rad_s2`` and slows to v_min at
    ``rates.acceleration_m_s2``; its centre moves meanwhile (dc/dt = (v + R omega) h). The
    lead state is the position and heading from which an instant backup flies the same
    circle at the same phase: the barrier of lead states credits only the turn that the
    aircraft can fly. Returns the lead's offset (..., 2) in the aircraft's own frame (x
    forward, y left), m, and its heading offset (...,) rad (ENU sense). The centre's motion
    is integrated by the midpoint rule on LEAD_QUADRATURE points of the entry (exact to
    about 1 m for J3Cub's 23 s from v_max to v_min).
    """
    w = limits.omega_max_rad_s
    radius = turn_radius_m(limits)
    speed = np.clip(np.asarray(speed_m_s, float), limits.v_min_m_s, limits.v_max_m_s)
    excess_v = (speed - limits.v_min_m_s)[..., None]
    excess_w = (np.clip(np.asarray(omega_enu_rad_s, float), -w, w) + w)[..., None]
    a, alpha = rates.acceleration_m_s2, rates.turn_acceleration_rad_s2
    roll_s = excess_w / alpha
    span = np.maximum(np.maximum(excess_v / a, roll_s), 1e-9)
    dt = span / LEAD_QUADRATURE
    t = (np.arange(LEAD_QUADRATURE) + 0.5) * dt
    rolling = np.minimum(t, roll_s)
    turned = excess_w * rolling - alpha * rolling**2 / 2.0  # beyond the steady backup's turn
    rate = np.maximum(excess_v - a * t, 0.0) + radius * np.maximum(excess_w - alpha * t, 0.0)
    shift = np.sum(rate * np.exp(1j * (turned - w * t)), axis=-1) * dt[..., 0]
    heading = (excess_w * roll_s / 2.0)[..., 0]
    # The lead position: on the same circle (centre c + shift) at the heading turned further.
    lead = shift + 1j * radius * (np.exp(1j * heading) - 1.0)
    return np.stack([lead.real, lead.imag], axis=-1), heading


def lead_geometry(
    relative_m: ArrayLike,
    other_velocity_m_s: ArrayLike,
    own_speed_m_s: float,
    own_omega_enu_rad_s: float,
    other_omega_enu_rad_s: ArrayLike,
    limits: DubinsLimits,
    rates: EntryRates,
) -> tuple[FloatArray, FloatArray]:
    """The relative positions (k, 2) and velocity directions (k, 2) of the others' lead
    states seen from this UAV's lead state, in the lead's frame (:func:`backup_lead`): what
    the turning-circle barrier takes for aircraft that enter the backup at finite rates."""
    r = np.asarray(relative_m, dtype=float).reshape(-1, 2)
    w = np.asarray(other_velocity_m_s, dtype=float).reshape(-1, 2)
    own_offset, own_heading = backup_lead(own_speed_m_s, own_omega_enu_rad_s, limits, rates)
    offsets, headings = backup_lead(
        np.hypot(w[:, 0], w[:, 1]), other_omega_enu_rad_s, limits, rates
    )
    phi = np.arctan2(w[:, 1], w[:, 0])
    c, s = np.cos(phi), np.sin(phi)
    moved = r + np.column_stack(
        [c * offsets[:, 0] - s * offsets[:, 1], s * offsets[:, 0] + c * offsets[:, 1]]
    )
    moved = moved - own_offset
    c0, s0 = np.cos(own_heading), np.sin(own_heading)
    lead_r = np.column_stack(
        [c0 * moved[:, 0] + s0 * moved[:, 1], -s0 * moved[:, 0] + c0 * moved[:, 1]]
    )
    lead_phi = phi + headings - own_heading
    return lead_r, np.column_stack([np.cos(lead_phi), np.sin(lead_phi)])


def turn_radius_m(limits: DubinsLimits) -> float:
    """R = v_min / omega_max: the radius of the backup turn, m."""
    return limits.v_min_m_s / limits.omega_max_rad_s


def barrier_constraints(
    relative_m: ArrayLike,
    other_velocity_m_s: ArrayLike,
    config: SafetyConfig,
    limits: DubinsLimits,
    course_rad: ArrayLike | None = None,
    turn_signs: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The constraints A [v, omega] <= b of the configured barrier, for any leading batch shape.

    relative_m: (..., k, 2) q_j - q_i in the UAV's own frame (x forward, y left), m;
    other_velocity_m_s: (..., k, 2) ground velocity of each j in the same frame, m/s;
    course_rad: (...,) the direction of the formation's p in the same frame (angle from x,
    counter-clockwise), rad: the course barrier's, and only its; turn_signs, its latched
    ways of turn (own (...), theirs (..., k); +1 left, -1 right: :func:`course_turn_signs`),
    None for the shorter ways.
    Returns A (..., k, 2), b (..., k) and the barrier values (..., k) (m or m^2).
    """
    r = np.asarray(relative_m, dtype=float)
    w = np.asarray(other_velocity_m_s, dtype=float)
    if r.shape != w.shape or r.ndim < 2 or r.shape[-1] != 2:
        raise ValueError(
            f"relative_m and other_velocity_m_s: expected equal shapes (..., k, 2), "
            f"got {r.shape} and {w.shape}"
        )
    if (config.barrier == "course") != (course_rad is not None):
        raise ValueError(
            f"course_rad is the course barrier's and it needs it (barrier {config.barrier}, "
            f"course_rad {'given' if course_rad is not None else 'None'})"
        )
    if config.barrier == "turning_circle":
        return _turning_circle_constraints(r, np.arctan2(w[..., 1], w[..., 0]), config, limits)
    if config.barrier == "course":
        course = np.asarray(course_rad, dtype=float)
        if course.shape != r.shape[:-2]:
            raise ValueError(
                f"course_rad: expected the batch shape {r.shape[:-2]} of relative_m, "
                f"got {course.shape}"
            )
        return _course_constraints(
            r, np.arctan2(w[..., 1], w[..., 0]), course, config, limits, turn_signs
        )
    if turn_signs is not None:
        raise ValueError(f"turn_signs are the course barrier's (barrier {config.barrier})")
    return _lookahead_constraints(r, w, config)


def _turning_circle_constraints(
    r: FloatArray, phi: FloatArray, config: SafetyConfig, limits: DubinsLimits
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """This UAV's half of dH/dt >= -gamma H for the others at r (..., k, 2) with relative
    heading phi (..., k), in its own frame (module docstring)."""
    radius = turn_radius_m(limits)
    sin, cos = np.sin(phi), np.cos(phi)
    # c_i - c_j with c_i = (0, -R) and c_j = r + R (sin phi, -cos phi).
    cx = -r[..., 0] - radius * sin
    cy = radius * (cos - 1.0) - r[..., 1]
    gap = np.hypot(cx, cy)
    ux = cx / np.where(gap > 0, gap, 1.0)
    s = np.sqrt(2.0 - 2.0 * cos + TURN_SMOOTHING**2)
    barrier = gap - radius * s - config.distance_m
    turn = radius * sin / s
    a = np.stack([-ux, -(radius * ux + turn)], axis=-1)
    # -L_i(z) <= -L_i(backup) + (gamma / 2) H, with -L_i(backup) = turn * omega_max.
    b = turn * limits.omega_max_rad_s + 0.5 * config.gamma_per_s * barrier
    return a, b, barrier


def course_backup(
    heading_rad: FloatArray,
    course_rad: FloatArray,
    tau_s: FloatArray,
    limits: DubinsLimits,
    turn_sign: ArrayLike | None = None,
) -> tuple[ComplexArray, ComplexArray, FloatArray]:
    """The course barrier's backup of aircraft with headings (...) onto the course (...), at
    v_min: a turn onto the course at the rate omega = sigma min(omega_max, k A) of the angle A
    still to turn (k = omega_max / COURSE_CAPTURE_RAD: at omega_max, then closing on p as
    e^{-k t} over the last COURSE_CAPTURE_RAD), the shorter way or the way of ``turn_sign``
    (..., +1 left, -1 right) when given (the latch of :func:`course_turn_signs`, up to
    COURSE_LONGEST_TURN_RAD the long way).

    tau_s (..., K) the times ahead, s. Returns, as complex numbers in the frame of the
    headings, the displacement at each time (..., K), m; its sensitivity to the heading
    d(displacement)/d(heading) (..., K), m/rad; and the backup's turn rate (...), rad/s.
    The backup is a time-invariant flow along its own heading, so a change of the start
    heading is a shift in time along it: the sensitivity is sigma v_min / omega_0
    (e^{i theta(tau)} - e^{i theta_0}), omega_0 the backup's rate at the start. It is first
    order in the heading even on course (v_min / k per radian), where the turn of a
    max-rate backup, R (1 - cos), is second order.
    """
    return _course_flight(heading_rad, course_rad, tau_s, limits, turn_sign)


def _course_turn(
    heading_rad: FloatArray, course_rad: FloatArray, turn_sign: ArrayLike | None
) -> tuple[FloatArray, FloatArray]:
    """The sign (+1 left, -1 right) and the angle, rad, of the backup's turn onto the course:
    the shorter way (left where it is 0 or pi), or the way of ``turn_sign`` unless that is
    longer than COURSE_LONGEST_TURN_RAD (as the latch has it: between two decisions a heading
    may cross p, where the latched way jumps to a whole turn and the shorter one does not)."""
    delta = np.angle(np.exp(1j * (course_rad - heading_rad)))  # (-pi, pi]: left at pi
    shorter = np.where(delta >= 0.0, 1.0, -1.0)
    if turn_sign is None:
        return shorter, np.abs(delta)
    sign = np.broadcast_to(np.asarray(turn_sign, dtype=float), delta.shape)
    angle = np.mod(sign * delta, 2.0 * np.pi)
    too_long = angle > COURSE_LONGEST_TURN_RAD
    return np.where(too_long, shorter, sign), np.where(too_long, np.abs(delta), angle)


def _capture_gain(limits: DubinsLimits) -> float:
    """k of the backup's turn rate k A near the course, 1/s."""
    return limits.omega_max_rad_s / COURSE_CAPTURE_RAD


def _capture_series(z: FloatArray, k: float) -> tuple[FloatArray, FloatArray]:
    """The odd and even parts of sum over n of s_n z^n / (n! n k), n = 1..COURSE_SERIES_TERMS,
    s_n = -1 where n mod 4 is 1 or 2, +1 otherwise (the signs of (-i)^n on its parts)."""
    square = z * z
    odd, even = np.zeros_like(z), np.zeros_like(z)
    for n in range(COURSE_SERIES_TERMS, 0, -1):
        coefficient = (-1.0 if n % 4 in (1, 2) else 1.0) / (math.factorial(n) * n * k)
        if n % 2:
            odd = odd * square + coefficient
        else:
            even = even * square + coefficient
    return z * odd, square * even


def _course_flight(
    heading_rad: FloatArray,
    course_rad: FloatArray,
    tau_s: FloatArray,
    limits: DubinsLimits,
    turn_sign: ArrayLike | None,
    with_sensitivity: bool = True,
) -> tuple[ComplexArray, ComplexArray, FloatArray]:
    """course_backup's displacement (..., K), sensitivity (..., K) (zeros without
    ``with_sensitivity``) and turn rate (...).

    Phase 1, while more than COURSE_CAPTURE_RAD is left: at omega_max for t1 = (A_0 - A_s) /
    omega_max, an arc of radius R. Phase 2: A(s) = A_2 e^{-k s} (A_2 = min(A_0, A_s)), the
    heading p - sigma A, so the displacement is v e^{i p} (s + sum over n >= 1 of
    (-i sigma A_2)^n (1 - e^{-n k s}) / (n! n k)), a series that COURSE_SERIES_TERMS sum to
    1e-9 of A_2 for A_s <= 0.5 rad.
    """
    w, v = limits.omega_max_rad_s, limits.v_min_m_s
    k = _capture_gain(limits)
    sign, angle = _course_turn(heading_rad, course_rad, turn_sign)
    sigma = sign[..., None]
    first = np.maximum(angle - COURSE_CAPTURE_RAD, 0.0)[..., None] / w  # t1 (..., 1)
    left = np.minimum(angle, COURSE_CAPTURE_RAD)[..., None]  # A_2
    turning = np.minimum(tau_s, first)
    cos, sin = np.cos(w * turning), np.sin(w * turning)
    start = np.exp(1j * heading_rad)[..., None]
    radius = turn_radius_m(limits)
    # e^{i theta} - e^{i theta_0} = e^{i theta_0} (cos(w t) - 1 + i sigma sin(w t)) over the
    # arc, t the time turned: real arithmetic (a complex exp costs three times as much).
    arc = radius * start * (sin + 1j * sigma * (1.0 - cos))  # -i sigma R (...)
    after = tau_s - turning  # s, the time in phase 2
    decay = np.exp(-k * after)  # x = e^{-k s}
    along = np.exp(1j * np.asarray(course_rad))[..., None]
    # (-i sigma)^n is -i sigma, -1, i sigma, 1, ...: the odd terms are imaginary, the even
    # ones real. Each part is P(A_2) - P(A_2 x) for a polynomial P of scalar coefficients
    # (_capture_series), summed by Horner's rule in real arithmetic.
    odd, even = _capture_series(left, k)
    odd_now, even_now = _capture_series(left * decay, k)
    real, imag = even - even_now, sigma * (odd - odd_now)
    shift = arc + v * along * ((after + real) + 1j * imag)
    rate = sign * np.minimum(w, k * angle)
    if not with_sensitivity:
        return shift, np.zeros_like(shift), rate
    # sigma v / omega_0 (e^{i theta(tau)} - e^{i theta_0}): over an arc start, R and the
    # heading reached; within the capture from the start, e^{i theta_0} (e^{i phi} - 1) / A_0
    # with phi = sigma A_0 (1 - x), evaluated as sigma (1 - x) (e^{i phi} - 1) / phi.
    heading_now = np.where(
        first > 0.0,
        start * (cos + 1j * sigma * sin) * np.exp(1j * sigma * left * (1.0 - decay)),
        0.0,
    )
    phi = sigma * left * (1.0 - decay)
    expm1_over = 1j * np.sinc(phi / np.pi) - 0.5 * phi * np.sinc(phi / (2.0 * np.pi)) ** 2
    sensitivity = np.where(
        first > 0.0,
        sigma * radius * (heading_now - start),
        (v / k) * start * (1.0 - decay) * expm1_over,
    )
    return shift, sensitivity, rate


def _course_shift(
    heading_rad: FloatArray,
    course_rad: FloatArray,
    tau_s: FloatArray,
    limits: DubinsLimits,
    turn_sign: ArrayLike | None = None,
) -> ComplexArray:
    """course_backup's displacement alone (..., K), m."""
    return _course_flight(heading_rad, course_rad, tau_s, limits, turn_sign, False)[0]


def _course_horizon_s(limits: DubinsLimits, *angles_rad: FloatArray) -> float:
    """The course barrier's search horizon, s: the longest of the backup turns ``angles_rad``
    (at least pi, the longest the shorter way) to within COURSE_CAPTURE_RAD, then
    COURSE_CAPTURE_SPANS time constants of the capture (the rest moves the pair by less than
    v_min / k e^{-spans} A_s, 0.005 m for J3Cub, closing at v_min A_s e^{-spans}, 2 mm/s)."""
    longest = max([np.pi, *(float(np.max(a, initial=0.0)) for a in angles_rad)])
    arc = (longest - COURSE_CAPTURE_RAD) / limits.omega_max_rad_s
    return arc + COURSE_CAPTURE_SPANS / _capture_gain(limits)


def _coarse_times(limits: DubinsLimits, horizon_s: float) -> FloatArray:
    """The course barrier's coarse search times over [0, horizon_s], at the spacing of
    COURSE_SAMPLES over pi / omega_max, s."""
    half_turn = np.pi / limits.omega_max_rad_s
    samples = COURSE_SAMPLES + max(
        0, math.ceil((COURSE_SAMPLES - 1) * (horizon_s / half_turn - 1.0) - 1e-9)
    )
    return np.linspace(0.0, horizon_s, samples)


def _course_coarse_closest(
    own_start: ComplexArray,
    own_heading: FloatArray,
    their_start: ComplexArray,
    their_heading: FloatArray,
    course: FloatArray,
    limits: DubinsLimits,
    horizon_s: float,
    own_sign: ArrayLike | None = None,
    their_sign: ArrayLike | None = None,
) -> FloatArray:
    """The coarse search of the course barrier: the sample of :func:`_coarse_times` at which
    the backups (onto ``course``, the observer's; turning the ways of own_sign / their_sign
    when given) of aircraft at own_start / own_heading and their_start / their_heading
    (complex m, rad) come closest, s. The arguments broadcast: each backup is flown for the
    shape it is given, so a fleet's can be flown once per aircraft and compared for every
    pair."""
    coarse = _coarse_times(limits, horizon_s)
    own = own_start[..., None] + _course_shift(own_heading, course, coarse, limits, own_sign)
    theirs = their_start[..., None] + _course_shift(
        their_heading, course, coarse, limits, their_sign
    )
    return coarse[np.argmin(np.abs(theirs - own), axis=-1)]


def _vertex_offset(lo: FloatArray, mid: FloatArray, hi: FloatArray) -> FloatArray:
    """Where the parabola through (-1, lo), (0, mid), (1, hi) is least, within [-1, 1]."""
    curvature = lo - 2.0 * mid + hi
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(curvature > 0, 0.5 * (lo - hi) / curvature, np.sign(lo - hi))
    return np.clip(offset, -1.0, 1.0)


def _course_constraints(
    r: FloatArray,
    phi: FloatArray,
    course: FloatArray,
    config: SafetyConfig,
    limits: DubinsLimits,
    turn_signs: tuple[ArrayLike, ArrayLike] | None = None,
    coarse: tuple[FloatArray, float] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """This UAV's half of dH/dt >= -gamma H for the course barrier (module docstring): the
    others at r (..., k, 2) with relative headings phi (..., k), the course (...) in the own
    frame; ``turn_signs`` (own (...), theirs (..., k)) the latched ways of the backups' turns
    (:func:`course_turn_signs`; None: the shorter ways); ``coarse`` the coarse search's
    result (..., k) and its horizon when the caller has them (:func:`_course_coarse_closest`,
    for a whole fleet at once).

    The time of the closest approach of the two backups is searched on a coarse grid over
    the longest backup turn (:func:`_course_horizon_s`), then on a fine one between the two
    coarse neighbours of the closest sample, then twice at the vertex of a parabola through
    three samples of the squared distance (smooth where the distance has a kink at 0). At
    that time d|gap|/dtau is about 0, as the feasibility of the halves needs (at a mere
    sample it can be 3 m/s).
    """
    own_course = course[..., None]  # (..., 1): the own backup is the same for every pair
    own_heading = np.zeros(phi.shape)
    own_sign = their_sign = both_signs = None
    if turn_signs is not None:
        own_sign = np.broadcast_to(np.asarray(turn_signs[0], dtype=float)[..., None], phi.shape)
        their_sign = np.asarray(turn_signs[1], dtype=float)
        both_signs = np.stack([own_sign, np.broadcast_to(their_sign, phi.shape)])
    start = r[..., 0] + 1j * r[..., 1]
    # Both backups of every pair flown in one call: the own on index 0, the other's on 1.
    both_headings = np.stack([own_heading, phi])
    both_courses = np.broadcast_to(own_course, both_headings.shape)

    def gap(tau: FloatArray) -> ComplexArray:
        """q_j - q_i when both have flown their backups for tau (..., k, K) or (K,), m."""
        own, theirs = _course_shift(both_headings, both_courses, tau, limits, both_signs)
        return start[..., None] + theirs - own

    if coarse is None:
        horizon = _course_horizon_s(
            limits,
            _course_turn(own_heading, own_course, own_sign)[1],
            _course_turn(phi, own_course, their_sign)[1],
        )
        samples = _coarse_times(limits, horizon)
        closest = samples[np.argmin(np.abs(gap(samples)), axis=-1)]
    else:
        closest, horizon = coarse
    step = horizon / (_coarse_times(limits, horizon).size - 1)
    first = np.maximum(closest - step, 0.0)
    fine_step = (np.minimum(closest + step, horizon) - first) / (COURSE_REFINE - 1)
    fine = first[..., None] + fine_step[..., None] * np.arange(COURSE_REFINE)
    square = np.abs(gap(fine)) ** 2
    centre = np.clip(np.argmin(square, axis=-1), 1, COURSE_REFINE - 2)[..., None]
    lo, mid, hi = (np.take_along_axis(square, centre + k, -1)[..., 0] for k in (-1, 0, 1))
    best = np.take_along_axis(fine, centre, -1)[..., 0] + fine_step * _vertex_offset(lo, mid, hi)
    spread = 0.25 * fine_step
    near = best[..., None] + spread[..., None] * np.array([-1.0, 0.0, 1.0])
    lo, mid, hi = np.moveaxis(np.abs(gap(np.clip(near, 0.0, horizon))) ** 2, -1, 0)
    best = np.clip(best + spread * _vertex_offset(lo, mid, hi), 0.0, horizon)[..., None]

    shifts, sensitivities, rates = course_backup(
        both_headings, both_courses, best, limits, both_signs
    )
    own_sensitivity, own_rate = sensitivities[0], rates[0]
    closest_gap = (start[..., None] + shifts[1] - shifts[0])[..., 0]
    distance = np.abs(closest_gap)
    barrier = distance - config.distance_m - COURSE_MARGIN_M
    u = closest_gap / np.where(distance > 0, distance, 1.0)
    # d|gap|/dt from this UAV's motion: -u . (v e^{i 0} + omega d(own)/d(heading)).
    a = np.stack([u.real, (np.conj(u) * own_sensitivity[..., 0]).real], axis=-1)
    b = a[..., 0] * limits.v_min_m_s + a[..., 1] * own_rate + 0.5 * config.gamma_per_s * barrier
    return a, b, barrier


def _lookahead_constraints(
    r: FloatArray, w: FloatArray, config: SafetyConfig
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """dB/dt >= -gamma B of the look-ahead point (module docstring)."""
    lookahead = config.barrier_radius_m - config.distance_m
    dx = r[..., 0] - lookahead
    dy = r[..., 1]
    barrier = dx * dx + dy * dy - config.barrier_radius_m**2
    a = np.stack([2.0 * dx, 2.0 * lookahead * dy], axis=-1)
    b = 2.0 * (dx * w[..., 0] + dy * w[..., 1]) + config.gamma_per_s * barrier
    return a, b, barrier


def _box_rows(
    x0: FloatArray, scale: FloatArray, limits: DubinsLimits
) -> tuple[FloatArray, FloatArray]:
    """The Dubins box as four rows G z <= c in the scaled variable z = (x - x0) / scale."""
    low = np.array([limits.v_min_m_s, -limits.omega_max_rad_s])
    high = np.array([limits.v_max_m_s, limits.omega_max_rad_s])
    n = x0.shape[0]
    g = np.zeros((n, 4, 2))
    g[:, 0, 0] = 1.0
    g[:, 1, 0] = -1.0
    g[:, 2, 1] = 1.0
    g[:, 3, 1] = -1.0
    c = np.stack(
        [
            (high[0] - x0[:, 0]) / scale[0],
            (x0[:, 0] - low[0]) / scale[0],
            (high[1] - x0[:, 1]) / scale[1],
            (x0[:, 1] - low[1]) / scale[1],
        ],
        axis=1,
    )
    return g, c


def _least_norm_point(g: FloatArray, c: FloatArray) -> tuple[FloatArray, BoolArray]:
    """argmin |z| subject to G z <= c, for N problems: g (N, M, 2), c (N, M).

    The optimum of a two-variable QP is z = 0, the projection of 0 on one constraint's line
    or the intersection of two lines; every candidate is formed and the feasible one of least
    norm kept. Rows with g = 0 and c = +inf are padding. Returns z (N, 2) and feasible (N,).
    """
    n, m = c.shape
    gx, gy = g[..., 0], g[..., 1]
    norm2 = gx * gx + gy * gy
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(norm2 > 0, c / np.where(norm2 > 0, norm2, 1.0), np.nan)
    projections = g * factor[..., None]  # (N, M, 2)
    first, second = np.triu_indices(m, k=1)
    g1, g2 = g[:, first], g[:, second]
    det = g1[..., 0] * g2[..., 1] - g1[..., 1] * g2[..., 0]
    c1, c2 = c[:, first], c[:, second]
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(np.abs(det) > 1e-12, det, np.nan)
        vx = (c1 * g2[..., 1] - c2 * g1[..., 1]) / safe
        vy = (g1[..., 0] * c2 - g2[..., 0] * c1) / safe
    vertices = np.stack([vx, vy], axis=-1)
    candidates = np.concatenate([np.zeros((n, 1, 2)), projections, vertices], axis=1)
    valid = np.all(np.isfinite(candidates), axis=-1)
    candidates = np.where(valid[..., None], candidates, 0.0)
    slack = c[:, None, :] - (
        candidates[:, :, None, 0] * gx[:, None, :] + candidates[:, :, None, 1] * gy[:, None, :]
    )
    tol = FEASIBILITY_TOLERANCE * (1.0 + np.abs(c[:, None, :]))
    ok = valid & np.all(slack >= -np.where(np.isfinite(tol), tol, 0.0), axis=-1)
    cost = np.where(ok, candidates[..., 0] ** 2 + candidates[..., 1] ** 2, np.inf)
    best = np.argmin(cost, axis=1)
    z = candidates[np.arange(n), best]
    return z, np.any(ok, axis=1)


def _safest(
    x0: FloatArray,
    a: FloatArray,
    b: FloatArray,
    scale: FloatArray,
    limits: DubinsLimits,
    backup: FloatArray | None = None,
) -> FloatArray:
    """The command of a grid on the Dubins box of least violation of the constraints (m/s).

    x0 (N, 2), a (N, K, 2), b (N, K). The violation is the sum over the constraints of the
    squared distance of the command beyond each, in the scaled variables of the QP (so that
    near and far aircraft, v and omega count alike): a smooth function of the geometry,
    whose least moves little from one decision to the next (the largest smallest margin,
    tried first, jumped between corners of the box as the worst constraint changed, and a
    pair that chattered between turns closed to 5 m on JSBSim). Ties: a right turn, then
    the nominal command.

    With the barrier's ``backup`` commands (N, 2) the candidates are the grid and the backup,
    and only those that do no worse than the backup on any broken constraint (a x <=
    max(b, a backup)): the backup keeps such a pair's barrier where it is once both fly it,
    while the least violation alone let pairs that the formation pressed together slip far
    below it (a grid start held infeasible for 2,572 steps closed to 26.5 m of D = 30 m).
    """
    v = np.linspace(limits.v_min_m_s, limits.v_max_m_s, FALLBACK_GRID[0])
    w = np.linspace(-limits.omega_max_rad_s, limits.omega_max_rad_s, FALLBACK_GRID[1])
    grid = np.stack(np.meshgrid(v, w, indexing="ij"), axis=-1).reshape(-1, 2)  # (P, 2)
    candidates = np.broadcast_to(grid, (x0.shape[0], *grid.shape))
    if backup is not None:
        candidates = np.concatenate([candidates, backup[:, None, :]], axis=1)  # (N, P + 1, 2)
    reach = np.einsum("npc,nkc->npk", candidates, a)  # a x of every candidate (N, P, K)
    norm = np.hypot(a[..., 0] * scale[0], a[..., 1] * scale[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        excess = (reach - b[:, None, :]) / norm[:, None, :]
    excess = np.where(np.isfinite(excess), np.maximum(excess, 0.0), 0.0)
    violation = np.sum(excess**2, axis=2)  # (N, P)
    z = (candidates - x0[:, None, :]) / scale
    right_turn = -candidates[..., 1] / limits.omega_max_rad_s
    score = -violation + 1e-9 * right_turn - 1e-11 * (z[..., 0] ** 2 + z[..., 1] ** 2)
    if backup is not None:
        held = np.maximum(b, reach[:, -1, :])  # the backup's own a x where it breaks b
        worse = np.any(
            reach > held[:, None, :] + FEASIBILITY_TOLERANCE * (1.0 + np.abs(held[:, None, :])),
            axis=2,
        )
        worse[:, -1] = False
        score = np.where(worse, -np.inf, score)
    best = np.argmax(score, axis=1)
    return np.asarray(candidates[np.arange(x0.shape[0]), best])


def solve_filter(
    nominal: ArrayLike,
    a: ArrayLike,
    b: ArrayLike,
    limits: DubinsLimits,
    backup: ArrayLike | None = None,
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """The filtered commands of N UAVs: nominal (N, 2) [v, omega], constraints a (N, K, 2),
    b (N, K) (padding rows: a = 0, b = +inf); ``backup`` (2,) or (N, 2) the barrier's backup
    command (None: none): where a QP is infeasible, the fallback does no
    worse than it on any broken constraint (:func:`_safest`).

    Returns the commands (N, 2), whether each was modified (N,) and whether its QP was
    feasible (N,). A command that meets every constraint is returned unchanged, bit for bit.
    """
    x0 = np.asarray(nominal, dtype=float)
    a_ = np.asarray(a, dtype=float)
    b_ = np.asarray(b, dtype=float)
    n = x0.shape[0]
    check_shape("nominal", x0.shape, (None, 2))
    check_shape("a", a_.shape, (n, None, 2))
    check_shape("b", b_.shape, (n, a_.shape[1]))
    low = np.array([limits.v_min_m_s, -limits.omega_max_rad_s])
    high = np.array([limits.v_max_m_s, limits.omega_max_rad_s])
    x0 = np.clip(x0, low, high)
    out = x0.copy()
    modified = np.zeros(n, dtype=bool)
    feasible = np.ones(n, dtype=bool)
    if a_.shape[1] == 0 or n == 0:
        return out, modified, feasible
    slack0 = b_ - np.einsum("nkc,nc->nk", a_, x0)
    violated = np.any(slack0 < 0, axis=1)
    if not np.any(violated):
        return out, modified, feasible
    rows = np.nonzero(violated)[0]
    scale = high - low
    x = x0[rows]
    ar, br = a_[rows], b_[rows]
    g_all = ar * scale
    c_all = br - np.einsum("nkc,nc->nk", ar, x)
    box_g, box_c = _box_rows(x, scale, limits)
    k = ar.shape[1]
    if k > SELECTED_CONSTRAINTS:
        # The most violated few first (scaled slack); the full set only where they miss.
        norm = np.sqrt(np.einsum("nkc,nkc->nk", g_all, g_all))
        with np.errstate(divide="ignore", invalid="ignore"):
            ranked = np.where(norm > 0, c_all / np.where(norm > 0, norm, 1.0), np.inf)
        pick = np.argsort(ranked, axis=1)[:, :SELECTED_CONSTRAINTS]
        g = np.take_along_axis(g_all, pick[..., None], axis=1)
        c = np.take_along_axis(c_all, pick, axis=1)
        z, ok = _least_norm_point(
            np.concatenate([g, box_g], axis=1), np.concatenate([c, box_c], axis=1)
        )
        slack = c_all - np.einsum("nkc,nc->nk", g_all, z)
        tol = FEASIBILITY_TOLERANCE * (1.0 + np.abs(np.where(np.isfinite(c_all), c_all, 0.0)))
        redo = ~ok | np.any(slack < -tol, axis=1)
        if np.any(redo):
            z_full, ok_full = _least_norm_point(
                np.concatenate([g_all[redo], box_g[redo]], axis=1),
                np.concatenate([c_all[redo], box_c[redo]], axis=1),
            )
            z[redo] = z_full
            ok[redo] = ok_full
    else:
        z, ok = _least_norm_point(
            np.concatenate([g_all, box_g], axis=1), np.concatenate([c_all, box_c], axis=1)
        )
    solved = np.clip(x + z * scale, low, high)
    if not np.all(ok):
        bad = ~ok
        fallback = None
        if backup is not None:
            fallback = np.broadcast_to(np.asarray(backup, float), x0.shape)[rows][bad]
            fallback = np.clip(fallback, low, high)
        solved[bad] = _safest(x[bad], ar[bad], br[bad], scale, limits, fallback)
    out[rows] = solved
    modified[rows] = True
    feasible[rows] = ok
    return out, modified, feasible


def _backup_command(config: SafetyConfig, limits: DubinsLimits) -> FloatArray | None:
    """The backup command [v_min, -omega_max] (2,) that an infeasible QP's fallback does no
    worse than (:func:`solve_filter`): the turning circles' right turn at omega_max.
    Flown by one UAV, it keeps its half of every pair's dH/dt >= -gamma H at the backup's own
    value, so a pair whose other UAV meets its half has dH/dt >= -gamma H / 2 and one where
    both fly it keeps H. None for the course barrier and the look-ahead: the look-ahead has
    no backup, and for the course barrier the rule was worse than the least violation alone
    (1,000 triangle starts: lowest 21.5 m, 0.7 % below D, against 30.2 m and none;
    docs/safety.md, "The fallback that holds")."""
    if config.barrier != "turning_circle":
        return None
    return np.array([limits.v_min_m_s, -limits.omega_max_rad_s])


def filter_command(
    nominal_speed_m_s: float,
    nominal_omega_enu_rad_s: float,
    relative_m: ArrayLike,
    other_velocity_m_s: ArrayLike,
    config: SafetyConfig,
    limits: DubinsLimits,
    course_rad: float | None = None,
    turn_signs: tuple[float, ArrayLike] | None = None,
) -> FilteredCommand:
    """The on-board filter of one UAV: relative positions (k, 2) and ground velocities (k, 2)
    of the aircraft it hears, in its own frame (x forward, y left); with the course barrier,
    the direction of p in that frame, rad, and the latched ways of turn (own, theirs (k,)) of
    :func:`course_turn_signs` (None: the shorter ways)."""
    r = np.asarray(relative_m, dtype=float).reshape(-1, 2)
    w = np.asarray(other_velocity_m_s, dtype=float).reshape(-1, 2)
    check_shape("other_velocity_m_s", w.shape, (r.shape[0], 2))
    course = None if course_rad is None else np.asarray(float(course_rad))
    signs = None
    if turn_signs is not None:
        theirs = np.asarray(turn_signs[1], dtype=float).reshape(-1)
        check_shape("turn_signs", theirs.shape, (r.shape[0],))
        signs = (np.asarray(float(turn_signs[0])), theirs)
    a, b, barrier = barrier_constraints(r, w, config, limits, course, signs)
    x, modified, feasible = solve_filter(
        np.array([[nominal_speed_m_s, nominal_omega_enu_rad_s]]),
        a[None],
        b[None],
        limits,
        _backup_command(config, limits),
    )
    return FilteredCommand(
        speed_m_s=float(x[0, 0]),
        omega_enu_rad_s=float(x[0, 1]),
        modified=bool(modified[0]),
        feasible=bool(feasible[0]),
        min_barrier=float(np.min(barrier)) if barrier.size else float("inf"),
    )


def filter_fleet(
    positions_m: ArrayLike,
    yaw_rad: ArrayLike,
    nominal: ArrayLike,
    speeds_m_s: ArrayLike,
    config: SafetyConfig,
    limits: DubinsLimits,
    courses_rad: ArrayLike | None = None,
    turn_signs: ArrayLike | None = None,
) -> tuple[FloatArray, BoolArray]:
    """The filter of every agent of B flights, each hearing all others of its flight.

    positions_m (B, n, 2) ENU; yaw_rad (B, n) ENU yaw; nominal (B, n, 2) [v, omega];
    speeds_m_s (B, n) the speed each agent is flying (its ground velocity is that along its
    yaw); courses_rad (B, n) the ENU angle of each agent's p and turn_signs (B, n) the
    latched ways of the backups' turns (:func:`course_turn_signs`; None: the shorter ways),
    the course barrier's.
    Returns the filtered commands (B, n, 2) and which QPs were infeasible (B, n).
    """
    q = np.asarray(positions_m, dtype=float)
    yaw = np.asarray(yaw_rad, dtype=float)
    x0 = np.asarray(nominal, dtype=float)
    speed = np.asarray(speeds_m_s, dtype=float)
    flights, n = yaw.shape
    check_shape("positions_m", q.shape, (flights, n, 2))
    check_shape("nominal", x0.shape, (flights, n, 2))
    check_shape("speeds_m_s", speed.shape, (flights, n))
    if config.barrier == "course":
        if courses_rad is None:
            raise ValueError("filter_fleet: the course barrier needs courses_rad")
        courses = np.asarray(courses_rad, dtype=float)
        check_shape("courses_rad", courses.shape, (flights, n))
        signs = None
        if turn_signs is not None:
            signs = np.asarray(turn_signs, dtype=float)
            check_shape("turn_signs", signs.shape, (flights, n))
        a, b, _ = _fleet_course_constraints(q, yaw, courses, config, limits, signs)
        a, b = a.reshape(flights, n, n, 2), b.reshape(flights, n, n)
    else:
        relative = _in_observer_frames(q[:, None, :, :] - q[:, :, None, :], yaw)
        ground = speed[..., None] * np.stack([np.cos(yaw), np.sin(yaw)], -1)
        velocity = _in_observer_frames(np.broadcast_to(ground[:, None], relative.shape), yaw)
        a, b, _ = barrier_constraints(relative, velocity, config, limits)
    eye = np.eye(n, dtype=bool)[None]
    a = np.where(eye[..., None], 0.0, a)
    b = np.where(eye, np.inf, b)
    x, _, feasible = solve_filter(
        x0.reshape(-1, 2),
        a.reshape(flights * n, n, 2),
        b.reshape(flights * n, n),
        limits,
        _backup_command(config, limits),
    )
    return x.reshape(flights, n, 2), ~feasible.reshape(flights, n)


def _in_observer_frames(vectors: FloatArray, yaw: FloatArray) -> FloatArray:
    """ENU vectors (B, i, j, 2) in the frame of observer i of yaw (B, i) (x forward, y left)."""
    c, s = np.cos(yaw)[:, :, None], np.sin(yaw)[:, :, None]
    east, north = vectors[..., 0], vectors[..., 1]
    return np.stack([c * east + s * north, -s * east + c * north], -1)


def _fleet_course_constraints(
    q: FloatArray,
    yaw: FloatArray,
    courses: FloatArray,
    config: SafetyConfig,
    limits: DubinsLimits,
    their_signs: FloatArray | None,
    rows: tuple[IntArray, IntArray] | None = None,
    own_signs: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The course barrier of observers of B flights against every aircraft of their flight:
    positions q (B, n, 2), yaw (B, n) and courses (B, n) ENU; their_signs (B, n) the ways of
    turn of each aircraft as the other (None: the shorter ways); rows (flights (m,),
    observers (m,)) the observers (None: every aircraft of every flight, flight by flight,
    m = B n) and own_signs (m,) their own ways (None: as in their_signs). Returns A
    (m, n, 2), b and the barrier values (m, n); the observer's own column is meaningless.

    The coarse search runs in ENU: where a flight shares its course, every aircraft's backup
    is flown once as the other and once more as an observer only where its own way differs,
    once per pair otherwise."""
    flights, n = yaw.shape
    fb, fi = np.divmod(np.arange(flights * n), n) if rows is None else rows
    same_signs = own_signs is None
    if same_signs and their_signs is not None:
        own_signs = their_signs[fb, fi]
    start = q[..., 0] + 1j * q[..., 1]
    own_start, own_yaw, own_course = start[fb, fi], yaw[fb, fi], courses[fb, fi]
    angles: list[FloatArray] = []
    signs: tuple[FloatArray, FloatArray] | None = None
    if their_signs is not None:
        assert own_signs is not None  # their ways when not given
        angles = [_course_turn(own_yaw, own_course, own_signs)[1]]
        angles.append(_course_turn(yaw, courses, their_signs)[1])
        signs = (own_signs, their_signs[fb])
    horizon = _course_horizon_s(limits, *angles)
    if bool(np.all(courses == courses[:, :1])):
        coarse = _coarse_times(limits, horizon)
        path = start[..., None] + _course_shift(yaw, courses[:, :1], coarse, limits, their_signs)
        own_path = path[fb, fi]
        if not same_signs:
            own_path = own_start[:, None] + _course_shift(
                own_yaw, own_course, coarse, limits, own_signs
            )
        gaps = np.abs(path[fb] - own_path[:, None, :])
        closest = coarse[np.argmin(gaps, axis=-1)]
    else:
        closest = _course_coarse_closest(
            own_start[:, None],
            own_yaw[:, None],
            start[fb],
            yaw[fb],
            own_course[:, None],
            limits,
            horizon,
            None if own_signs is None else own_signs[:, None],
            None if their_signs is None else their_signs[fb],
        )
    relative = _in_observer_frames((q[fb] - q[fb, fi][:, None, :])[None], own_yaw[None])[0]
    phi = np.angle(np.exp(1j * (yaw[fb] - own_yaw[:, None])))
    return _course_constraints(
        relative, phi, own_course - own_yaw, config, limits, signs, (closest, horizon)
    )


def course_turn_signs(
    positions_m: ArrayLike,
    yaw_rad: ArrayLike,
    courses_rad: ArrayLike,
    turn_signs: ArrayLike,
    config: SafetyConfig,
    limits: DubinsLimits,
) -> FloatArray:
    """The latch of the course backups' ways of turn, for every aircraft of B flights each
    hearing all others of its flight: positions_m (B, n, 2), yaw_rad (B, n) and courses_rad
    (B, n) ENU, turn_signs (B, n) the ways latched at the last decision (+1 left, -1 right,
    0 none yet). Returns the ways (B, n) for this one.

    The shorter way flips where a heading crosses the one opposite p, and the barrier jumps
    with it (the law may turn an aircraft that way). A latched way is kept through it, and
    the backup then turns the long way; it returns to the shorter way only when that does not
    lower the aircraft's least barrier below min(0, its least barrier now) (the others' ways
    as latched), so that the filter's invariant holds across the change, or at once past
    COURSE_LONGEST_TURN_RAD (there the change is a jump again). An aircraft without a way
    yet takes the shorter one; on course either way is the same backup.
    """
    q = np.asarray(positions_m, dtype=float)
    yaw = np.asarray(yaw_rad, dtype=float)
    courses = np.asarray(courses_rad, dtype=float)
    signs = np.asarray(turn_signs, dtype=float)
    flights, n = yaw.shape
    check_shape("positions_m", q.shape, (flights, n, 2))
    check_shape("courses_rad", courses.shape, (flights, n))
    check_shape("turn_signs", signs.shape, (flights, n))
    delta = np.angle(np.exp(1j * (courses - yaw)))
    shorter = _course_turn(yaw, courses, None)[0]
    latched = np.where(signs == 0.0, shorter, _course_turn(yaw, courses, signs)[0])
    asking = (latched != shorter) & (np.mod(latched * delta, 2.0 * np.pi) > np.pi)
    if n < 2 or not np.any(asking):
        return np.where(asking, shorter, latched)  # alone, the shorter way is safe
    # Only the rows of the aircraft asking, each twice: with its latched way (now) and with
    # the shorter one (then), against the others' latched ways, in one call.
    flight, agent = np.nonzero(asking)
    asked = flight.size
    rows = (np.concatenate([flight, flight]), np.concatenate([agent, agent]))
    own = np.concatenate([latched[flight, agent], shorter[flight, agent]])
    _, _, values = _fleet_course_constraints(q, yaw, courses, config, limits, latched, rows, own)
    values[np.arange(2 * asked), rows[1]] = np.inf  # not against itself
    least = np.min(values, axis=-1)
    switch = least[asked:] >= np.minimum(least[:asked], 0.0)
    signs_now = latched.copy()
    signs_now[flight[switch], agent[switch]] = shorter[flight[switch], agent[switch]]
    return signs_now

"""The Dubins unicycle (14) with constraints (15), closed with a formation law.

State: poses (n, 3) [east_m, north_m, yaw_rad] in ENU, yaw from east,
counter-clockwise. Vectorised over agents: no loop over agents inside a step.

simulate_batch flies B flights at once: initial poses (B, n, 3), and per flight
a gain scale and a desired speed. Its fixed-step RK4 evaluates the law and (14)
for every agent of every flight in one pass of array operations, on arrays
laid out (3, n, B): component, agent, flight. The sums over each agent's edges
take the positions as complex numbers east + i north, (n, B), through two sparse
products in scipy's own CSR kernel: an (m, n) difference, exact with its +-1
entries, and an (n, m) gather whose complex entries are the gain blocks
[[a, b], [-b, a]] as a - i b (the kernel's complex product forms a rx + b ry and
a ry - b rx as edge_terms does, with no fused multiply-add, unlike numpy's
AVX-512 complex multiply), each row listing its directed edges in the order
np.add.at sums them in FormationLaw.formation_term; the law (20)/(21) repeats
unicycle_command's operations, in its order, on split components. A flight of
a batch is therefore bit for bit that flight alone, and bit for bit the RK4 on
FormationLaw.commands that simulate ran before (tests/guidance/test_simulator_batch.py
checks both). The law is restated here, not called, because numpy's per-call
overhead dominates: unicycle_command on (..., 2) arrays costs about 100 us a call
at 1000 agents, this whole pass a few tens. simulate (one flight) runs the
same RK4 with B = 1.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

# scipy's own kernel behind csr_matrix @ dense, called without the operator's per-call
# checks and allocations (about 15 us a call, a quarter of a stage at 1,000 agents).
# Private to scipy, so looked up with a fallback to the public operator (the same kernel,
# hence the same numbers); tests/guidance/test_simulator_batch.py holds it to them.
try:
    from scipy.sparse import _sparsetools

    _CSR_MATVECS = getattr(_sparsetools, "csr_matvecs", None)
    _CSR_MATVEC = getattr(_sparsetools, "csr_matvec", None)
except ImportError:  # a scipy that moved its private kernels
    _CSR_MATVECS = _CSR_MATVEC = None

from guidance.control_laws import FeedForward, FormationLaw
from guidance.errors import ShapeError, check_shape
from guidance.mission import INTEGRATORS, IntegratorName
from guidance.navigation import DirectionPlan
from guidance.safety import SafetyConfig, course_turn_signs, filter_fleet

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
_Array = TypeVar("_Array", FloatArray, ComplexArray)


@dataclass(frozen=True)
class ActuatorLag:
    """The autopilot's lag behind the law's commands, for the unicycle (simulate_batch).

    The flown speed and turn rate are states: dv/dt = clip((v_cmd - v) / tau_v, +-a_max),
    domega/dt = (omega_cmd - omega) / tau_omega. Both start at the flight's desired speed
    and 0 (trimmed straight flight, as the JSBSim aircraft start). Being lags of commands
    inside the Dubins limits, the flown v and omega stay inside them.
    """

    speed_time_constant_s: float
    """tau_v of the airspeed loop, s."""
    turn_rate_time_constant_s: float
    """tau_omega of the turn-rate loop (roll and heading dynamics), s."""
    max_acceleration_m_s2: float | None = None
    """a_max, the airspeed reference's ramp limit, m/s^2 (None: no limit)."""

    def __post_init__(self) -> None:
        for name in ("speed_time_constant_s", "turn_rate_time_constant_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        a = self.max_acceleration_m_s2
        if a is not None and not (np.isfinite(a) and a > 0):
            raise ValueError(f"max_acceleration_m_s2 must be positive and finite, got {a!r}")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A simulated run, sampled every output step."""

    times_s: FloatArray
    """(T,) sample times, s."""
    poses: FloatArray
    """(T, n, 3) poses [east_m, north_m, yaw_rad] (ENU, yaw from east, CCW)."""
    commands: FloatArray
    """(T, n, 2) commands in force at each sample: [v_m_s, omega_rad_s]."""
    directions: FloatArray
    """(T, n, 2) the unit desired direction p of each agent at each sample."""


@dataclass(frozen=True, eq=False)
class BatchSimulationResult:
    """B flights of one formation, sampled at the same times."""

    times_s: FloatArray
    """(T,) sample times, s."""
    poses: FloatArray
    """(B, T, n, 3) poses [east_m, north_m, yaw_rad] (ENU, yaw from east, CCW)."""
    commands: FloatArray
    """(B, T, n, 2) commands in force at each sample: [v_m_s, omega_rad_s]."""
    directions: FloatArray
    """(B, T, n, 2) the unit desired direction p of each agent at each sample."""
    gain_scales: FloatArray
    """(B,) factor on the law's gains in each flight."""
    speeds_m_s: FloatArray
    """(B,) desired speed c of each flight, m/s."""
    safety_infeasible_steps: FloatArray | None = None
    """(B,) with the safety filter on: steps at which some agent's QP was infeasible (the
    safest command flown instead); None with the filter off."""

    @property
    def flight_count(self) -> int:
        """Number of flights B."""
        return int(self.poses.shape[0])

    def flight(self, index: int) -> SimulationResult:
        """Flight ``index`` as a SimulationResult (views, no copy)."""
        return SimulationResult(
            self.times_s, self.poses[index], self.commands[index], self.directions[index]
        )


def unicycle_rates(poses: FloatArray, commands: FloatArray) -> FloatArray:
    """(14): d/dt [x, y, theta] for poses (n, 3) under commands (n, 2) [v, omega]."""
    theta = poses[:, 2]
    v = commands[:, 0]
    return np.stack([v * np.cos(theta), v * np.sin(theta), commands[:, 1]], axis=1)


def simulate(
    law: FormationLaw,
    plan: DirectionPlan,
    initial_poses: ArrayLike,
    duration_s: float,
    step_s: float,
    integrator: IntegratorName = "rk4",
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Fly ``law`` on Dubins unicycles from ``initial_poses`` (n, 3) for ``duration_s``.

    rk4 is a fixed-step classical Runge-Kutta with the law evaluated at every
    stage (continuous feedback), run as a batch of one flight (simulate_batch);
    ode45 is scipy's adaptive RK45 with rtol = atol = 1e-6, as the authors'
    MATLAB runs. Samples every ``step_s``. ``progress`` is called with the
    simulated time after each sample.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    _check_span(duration_s, step_s)
    x0 = np.array(initial_poses, dtype=float)
    n = law.agent_count
    check_shape("initial_poses", x0.shape, (n, 3))
    if integrator == "rk4":
        batch = simulate_batch(law, plan, x0[None], duration_s, step_s, progress=progress)
        return batch.flight(0)
    steps = round(duration_s / step_s)
    times = np.arange(steps + 1, dtype=float) * step_s
    poses = np.empty((steps + 1, n, 3))
    commands = np.empty((steps + 1, n, 2))
    directions = np.empty((steps + 1, n, 2))
    followed = plan.follow(x0[:, :2], None)

    def rates(state: FloatArray, p: FloatArray, ff: FeedForward | None) -> FloatArray:
        return unicycle_rates(state, law.commands(state, p, ff))

    def flat_rates(
        p: FloatArray, ff: FeedForward | None = None
    ) -> Callable[[float, FloatArray], FloatArray]:
        return lambda _t, y: rates(y.reshape(n, 3), p, ff).reshape(-1)

    x = x0
    dense: FloatArray | None = None
    if plan.waypoints_m is None:
        # One adaptive solve over the whole span when p never changes.
        p0 = followed.directions
        solution = solve_ivp(
            flat_rates(p0), (0.0, float(times[-1])), x0.reshape(-1),
            method="RK45", t_eval=times, rtol=1e-6, atol=1e-6,
        )  # fmt: skip
        if not solution.success:
            raise RuntimeError(f"ode45 failed: {solution.message}")
        dense = np.asarray(solution.y.T.reshape(-1, n, 3))
    for k in range(steps + 1):
        if dense is not None:
            x = dense[k]
        p = followed.directions
        ff = followed.feedforward()
        poses[k] = x
        directions[k] = p
        commands[k] = law.commands(x, p, ff)
        if progress is not None:
            progress(float(times[k]))
        if k == steps or dense is not None:
            continue
        solution = solve_ivp(
            flat_rates(p, ff), (0.0, step_s), x.reshape(-1), method="RK45", rtol=1e-6, atol=1e-6
        )
        if not solution.success:
            raise RuntimeError(f"ode45 failed at t = {times[k]:.2f} s: {solution.message}")
        x = solution.y[:, -1].reshape(n, 3)
        followed = plan.follow(x[:, :2], followed)
    return SimulationResult(times, poses, commands, directions)


def _check_span(duration_s: float, step_s: float) -> None:
    if not (np.isfinite(duration_s) and duration_s > 0 and np.isfinite(step_s) and step_s > 0):
        raise ValueError(f"duration and step must be positive, got {duration_s}, {step_s}")


def _per_flight(name: str, values: ArrayLike | None, default: float, flights: int) -> FloatArray:
    """A (B,) array of positive finite values, ``default`` for each flight if None."""
    if values is None:
        return np.full(flights, default)
    out = np.array(values, dtype=float)
    check_shape(name, out.shape, (flights,))
    if not np.all(np.isfinite(out) & (out > 0)):
        raise ValueError(f"{name} must be positive and finite, got {out.tolist()}")
    return out


def simulate_batch(
    law: FormationLaw,
    plan: DirectionPlan,
    initial_poses: ArrayLike,
    duration_s: float,
    step_s: float,
    *,
    gain_scales: ArrayLike | None = None,
    speeds_m_s: ArrayLike | None = None,
    sample_every_steps: int = 1,
    progress: Callable[[float], None] | None = None,
    safety: SafetyConfig | None = None,
    lag: ActuatorLag | None = None,
) -> BatchSimulationResult:
    """Fly B flights of ``law`` at once with fixed-step RK4, from ``initial_poses`` (B, n, 3).

    gain_scales: (B,) factor on the law's gains per flight (default 1: the
    law's gains as they are); speeds_m_s: (B,) desired speed c per flight, m/s
    (default the law's). Each flight follows ``plan``, every agent tracking its
    own leg of a route. A sample is kept every ``sample_every_steps`` steps of
    ``step_s`` and at the end: the history takes B T n 56 bytes, so thin it for
    large batches. ``progress`` is called with the simulated time after each sample.
    ``safety`` applies the safety filter (guidance.safety) to every agent's command at every
    evaluation of the law, each agent hearing every other of its flight, the others' ground
    velocity taken from their previous evaluation's commands. ``lag`` flies the law's
    commands through ActuatorLag's first-order lags (the commands kept are the law's; the
    flown speed and turn rate show in the poses).

    Without a lag, a flight gives the same numbers, bit for bit, as simulate() of the law with
    its gains scaled by the flight's factor and its speed set to the flight's.
    """
    _check_span(duration_s, step_s)
    if not (isinstance(sample_every_steps, int) and sample_every_steps >= 1):
        raise ValueError(f"sample_every_steps must be a positive integer, got {sample_every_steps}")
    x0 = np.array(initial_poses, dtype=float)
    n = law.agent_count
    check_shape("initial_poses", x0.shape, (None, n, 3))
    flights = x0.shape[0]
    if flights == 0:
        raise ShapeError("initial_poses: a batch needs at least one flight")
    if not np.all(np.isfinite(x0)):
        raise ValueError("initial_poses must be finite")
    scales = None if gain_scales is None else _per_flight("gain_scales", gain_scales, 1.0, flights)
    speeds = _per_flight("speeds_m_s", speeds_m_s, law.params.speed_m_s, flights)
    loop: _ClosedLoop | _LawLoop | _LaggedLoop
    if law.params.orientation is not None:
        if gain_scales is not None or speeds_m_s is not None or safety is not None:
            raise ValueError(
                "the oriented law flies batches without per-flight scales or speeds and "
                "without the safety filter"
            )
        loop = _LawLoop(law, flights)
    else:
        loop = _ClosedLoop(law, flights, scales, None if speeds_m_s is None else speeds, safety)
    components = 3
    if lag is not None:
        loop = _LaggedLoop(loop, lag, n, flights)
        components = 5

    steps = round(duration_s / step_s)
    kept = [k for k in range(steps + 1) if k % sample_every_steps == 0 or k == steps]
    times = np.asarray(kept, dtype=float) * step_s
    poses = np.empty((flights, len(kept), n, 3))
    commands = np.empty((flights, len(kept), n, 2))
    directions = np.empty((flights, len(kept), n, 2))

    state = np.empty((components, n, flights))  # (3, n, B), or (5, n, B) with v, omega flown
    state[:3] = x0.transpose(2, 1, 0)
    if lag is not None:
        state[_LaggedLoop.SPEED] = speeds[None, :]
        state[_LaggedLoop.TURN_RATE] = 0.0
    route = plan.waypoints_m is not None
    if plan.fillet is not None and not isinstance(
        loop.inner if isinstance(loop, _LaggedLoop) else loop, _LawLoop
    ):
        raise ValueError("a filleted route needs the oriented law (guidance.orientation)")
    agents = np.tile(np.arange(n), flights)
    followed = plan.follow(x0[..., :2].reshape(-1, 2), None, agents)
    half = 0.5 * step_s
    sixth = step_s / 6.0
    k1, k2, k3, k4 = (np.empty_like(state) for _ in range(4))
    stage = np.empty_like(state)
    sample = 0
    p = followed.directions  # (B n, 2)
    direction = loop.directions(p)
    loop.feedforward = followed.feedforward()
    for k in range(steps + 1):
        if route and k > 0:
            p = followed.directions
            direction = loop.directions(p)
            loop.feedforward = followed.feedforward()
        loop.begin_step(state, direction)
        loop.rates(state, direction, k1)
        if loop.infeasible is not None:
            loop.infeasible_steps += np.any(loop.infeasible, axis=0)
        if k == kept[sample]:
            poses[:, sample] = state[:3].transpose(2, 1, 0)
            commands[:, sample] = loop.command.transpose(2, 1, 0)
            directions[:, sample] = p.reshape(flights, n, 2)
            sample += 1
            if progress is not None:
                progress(float(k * step_s))
        if k == steps:
            break
        np.multiply(k1, half, out=stage)
        stage += state
        loop.rates(stage, direction, k2)
        np.multiply(k2, half, out=stage)
        stage += state
        loop.rates(stage, direction, k3)
        np.multiply(k3, step_s, out=stage)
        stage += state
        loop.rates(stage, direction, k4)
        # x + (h / 6) (k1 + 2 k2 + 2 k3 + k4), summed left to right as simulate always has.
        np.multiply(k2, 2.0, out=stage)
        np.add(k1, stage, out=stage)
        np.multiply(k3, 2.0, out=k1)
        stage += k1
        stage += k4
        stage *= sixth
        state += stage
        if route:
            positions = state[:2].transpose(2, 1, 0).reshape(-1, 2)
            followed = plan.follow(positions, followed, agents)
    return BatchSimulationResult(
        times,
        poses,
        commands,
        directions,
        np.ones(flights) if scales is None else scales,
        speeds,
        None if safety is None else loop.infeasible_steps,
    )


def _csr_times(matrix: sp.csr_matrix, x: _Array, out: _Array) -> _Array:
    """``matrix @ x`` into ``out`` (C-contiguous (rows, k) and (columns, k) arrays): the
    kernel csr_matrix @ calls, so the same sums in the same order."""
    if _CSR_MATVECS is None:
        np.copyto(out, matrix @ x)
        return out
    out.fill(0.0)
    rows, columns = matrix.shape
    if x.shape[1] == 1 and _CSR_MATVEC is not None:
        # One column (one flight) as the operator takes it: the vector kernel, twice as fast.
        _CSR_MATVEC(
            rows, columns, matrix.indptr, matrix.indices, matrix.data, x.ravel(), out.ravel()
        )
        return out
    _CSR_MATVECS(
        rows, columns, x.shape[1], matrix.indptr, matrix.indices, matrix.data,
        x.ravel(), out.ravel(),
    )  # fmt: skip
    return out


class _LaggedLoop:
    """A loop whose commands are flown through ActuatorLag: the state (5, n, B) holds
    [east, north, yaw, v flown, omega flown]; the inner loop sees the pose alone."""

    SPEED = 3
    TURN_RATE = 4

    def __init__(
        self, inner: _ClosedLoop | _LawLoop, lag: ActuatorLag, n: int, flights: int
    ) -> None:
        self.inner = inner
        self.inv_tau_v = 1.0 / lag.speed_time_constant_s
        self.inv_tau_omega = 1.0 / lag.turn_rate_time_constant_s
        self.max_acceleration = lag.max_acceleration_m_s2
        self.pose_rates = np.empty((3, n, flights))
        # The same array object as the inner loop's: simulate_batch adds to it in place.
        self.infeasible_steps = inner.infeasible_steps

    @property
    def command(self) -> FloatArray:
        """(2, n, B) the law's commands of the last evaluation [v, omega]."""
        return self.inner.command

    @property
    def infeasible(self) -> NDArray[np.bool_] | None:
        """The inner loop's safety-filter infeasibility of the last evaluation."""
        return self.inner.infeasible

    @property
    def feedforward(self) -> FeedForward | None:
        """The inner loop's feed-forward of a turning p (a filleted corner)."""
        return self.inner.feedforward

    @feedforward.setter
    def feedforward(self, value: FeedForward | None) -> None:
        self.inner.feedforward = value

    def directions(self, p: FloatArray) -> FloatArray:
        return self.inner.directions(p)

    def begin_step(self, state: FloatArray, direction: FloatArray) -> None:
        """The inner loop's, on the poses of the state (5, n, B)."""
        self.inner.begin_step(state[:3], direction)

    def rates(self, state: FloatArray, direction: FloatArray, out: FloatArray) -> None:
        """d/dt of the state (5, n, B) into ``out`` (5, n, B): (14) at the flown v and
        omega, and their lags behind the law's commands."""
        self.inner.rates(state[:3], direction, self.pose_rates)
        command = self.inner.command
        v, omega = state[self.SPEED], state[self.TURN_RATE]
        np.cos(state[2], out=out[0])
        out[0] *= v
        np.sin(state[2], out=out[1])
        out[1] *= v
        out[2] = omega
        np.subtract(command[0], v, out=out[self.SPEED])
        out[self.SPEED] *= self.inv_tau_v
        if self.max_acceleration is not None:
            np.clip(
                out[self.SPEED], -self.max_acceleration, self.max_acceleration, out=out[self.SPEED]
            )
        np.subtract(command[1], omega, out=out[self.TURN_RATE])
        out[self.TURN_RATE] *= self.inv_tau_omega


class _LawLoop:
    """The closed loop through FormationLaw.commands itself, for laws _ClosedLoop does not
    restate (the orientation term): slower, and identical to the vectorised law by
    construction. Same layout and interface as _ClosedLoop."""

    def __init__(self, law: FormationLaw, flights: int) -> None:
        self.law = law
        self.n = law.agent_count
        self.flights = flights
        self.command = np.empty((2, self.n, flights))
        self.infeasible: NDArray[np.bool_] | None = None  # no safety filter on this path
        self.infeasible_steps = np.zeros(flights)
        self.feedforward: FeedForward | None = None
        """The route's feed-forward of the current step, rows (B n, ...) (None: none)."""

    def directions(self, p: FloatArray) -> FloatArray:
        """p (B n, 2) as (B, n, 2)."""
        return np.ascontiguousarray(p.reshape(self.flights, self.n, 2))

    def begin_step(self, state: FloatArray, direction: FloatArray) -> None:
        """Nothing: no safety filter on this path."""

    def rates(self, state: FloatArray, direction: FloatArray, out: FloatArray) -> None:
        """(14) under the law: d/dt of the state (3, n, B) into ``out``; keeps the commands."""
        poses = state.transpose(2, 1, 0)
        ff = self.feedforward
        if ff is not None:
            ff = FeedForward(
                ff.velocity_m_s.reshape(self.flights, self.n, 2),
                ff.turn_rate_rad_s.reshape(self.flights, self.n),
            )
        commands = self.law.commands(poses, direction, ff)  # (B, n, 2)
        np.copyto(self.command, commands.transpose(2, 1, 0))
        out[0] = self.command[0] * np.cos(state[2])
        out[1] = self.command[0] * np.sin(state[2])
        out[2] = self.command[1]


class _ClosedLoop:
    """The law (2) or (9) with (20) or (21), closed with (14), for B flights at once.

    Arrays are laid out component first, then agent, then flight: state (3, n, B)
    [east, north, yaw], (east, north) pairs and commands (2, n, B), so every operation
    runs over n B contiguous numbers. The sums over edges take the positions as complex
    numbers east + i north, (n, B). See the module docstring for why the law is restated
    here and how it stays identical.
    """

    feedforward: FeedForward | None = None
    """Never set: a filleted route flies the oriented law (_LawLoop)."""

    def __init__(
        self,
        law: FormationLaw,
        flights: int,
        gain_scales: FloatArray | None,
        speeds_m_s: FloatArray | None,
        safety: SafetyConfig | None = None,
    ) -> None:
        n = law.agent_count
        self.safety = safety
        self.flown_speed: FloatArray | None = None  # (n, B) last filtered v: others' speed
        self.infeasible: NDArray[np.bool_] | None = None  # (n, B) of the last evaluation
        self.infeasible_steps = np.zeros(flights)
        self.turn_signs = np.zeros((n, flights))  # (n, B) the course backups' latched turns
        owner, neighbour, blocks = law.gains.directed_blocks()
        m = owner.shape[0] // 2
        self.n = n
        self.flights = flights
        self.params = law.params
        # directed_blocks lists each edge (i, j), i < j, as i -> j with [[a, b], [-b, a]],
        # then as j -> i with the transpose; the relative position flips sign.
        a = blocks[:m, 0, 0]
        b = blocks[:m, 0, 1]
        # q_j - q_i per edge: -1 and +1 in each row, so the product is the exact difference.
        self.difference = sp.csr_matrix(
            (
                np.tile([-1.0 + 0j, 1.0 + 0j], m),
                (np.repeat(np.arange(m), 2), np.stack([owner[:m], neighbour[:m]], 1).reshape(-1)),
            ),
            shape=(m, n),
        )
        self.difference.sort_indices()
        # u_i sums its directed edges' terms in directed-edge order (as np.add.at): row i of
        # the gather lists them in that order (not by column), which the kernel keeps.
        order = np.argsort(owner, kind="stable")
        self.folded = gain_scales is None and law.params.scale_term is None
        if self.folded:
            # The gather applies the gains itself: i -> j is (a - i b) r, and j -> i, the
            # transpose on -r, is (-a - i b) r, with the products edge_terms forms.
            data = np.concatenate([a - 1j * b, -a - 1j * b])
            columns = np.concatenate([np.arange(m), np.arange(m)])
        else:
            data = np.ones(2 * m, dtype=complex)
            columns = np.arange(2 * m)
        self.gather = sp.csr_matrix(
            (data[order], columns[order], np.searchsorted(owner[order], np.arange(n + 1))),
            shape=(n, m if self.folded else 2 * m),
        )
        a, b = a[:, None], b[:, None]
        if gain_scales is not None:
            # What EdgeGains.scaled computes: a * s and b * s.
            a = a * gain_scales[None, :]
            b = b * gain_scales[None, :]
        self.a, self.b, self.minus_b = a, b, -b
        self.scale_term = law.params.scale_term
        self.desired: FloatArray | None = None
        if self.scale_term is not None and law.edge_distances_m is not None:
            self.desired = np.asarray(law.edge_distances_m, dtype=float)[:, None]
        self.positions: ComplexArray = np.empty((n, flights), dtype=np.complex128)  # east + i north
        self.relative: ComplexArray = np.empty((m, flights), dtype=np.complex128)  # q_j - q_i
        self.terms: ComplexArray = np.empty((2 * m, flights), dtype=np.complex128)
        self.edge_products = np.empty((4, m, flights))
        self.u: ComplexArray = np.empty((n, flights), dtype=np.complex128)
        params = law.params
        speed = params.speed_m_s if speeds_m_s is None else speeds_m_s[None, :]
        # Factors on (h . p, h_perp . p): c and k c, as unicycle_command forms them.
        self.direction_gain = np.stack(
            np.broadcast_arrays(speed, params.turn_gain_rad_per_m * speed)
        ).reshape(2, 1, -1)
        self.turn_gain = params.turn_gain_rad_per_m
        limits = params.limits
        # (along, across) saturation of (21)-(24), then v in [v_min, v_max], |omega| <= omega_max.
        self.term_low = np.array([-limits.u_max_m_s, -limits.omega_max_rad_s]).reshape(2, 1, 1)
        self.term_high = -self.term_low
        self.command_low = np.array([limits.v_min_m_s, -limits.omega_max_rad_s]).reshape(2, 1, 1)
        self.command_high = np.array([limits.v_max_m_s, limits.omega_max_rad_s]).reshape(2, 1, 1)
        self.u_parts = _components(self.u)  # (2, n, B) view: (east, north)
        shape = (2, n, flights)
        self.heading = np.empty(shape)  # (cos, sin) of the yaw
        self.direction: FloatArray | None = None  # the last p (2, n, B) or (2, 1, 1) and
        self.swapped_direction = np.empty(0)  # (north, east) of it
        self.products = np.empty(shape)
        self.formation = np.empty(shape)  # (h . u, h_perp . u)
        self.command = np.empty(shape)  # (v, omega)

    @property
    def v(self) -> FloatArray:
        """(n, B) speed commands of the last evaluation, m/s."""
        return self.command[0]

    @property
    def omega(self) -> FloatArray:
        """(n, B) turn-rate commands of the last evaluation, rad/s."""
        return self.command[1]

    def directions(self, p: FloatArray) -> FloatArray:
        """p (B n, 2) as (2, n, B), or (2, 1, 1) when every agent has the same."""
        if np.all(p == p[0]):
            return p[0].reshape(2, 1, 1).copy()
        return np.ascontiguousarray(p.reshape(self.flights, self.n, 2).transpose(2, 1, 0))

    def formation_term(self, state: FloatArray) -> ComplexArray:
        """u (n, B) as east + i north, from the state (3, n, B).

        Per directed edge, A_owner,neighbour (q_neighbour - q_owner) as edge_terms
        computes it: (a - i b)(rx + i ry) = (a rx + b ry) + i (a ry - b rx).
        """
        z = self.positions
        np.copyto(z.real, state[0])
        np.copyto(z.imag, state[1])
        relative = _csr_times(self.difference, z, self.relative)
        if self.folded:
            return _csr_times(self.gather, relative, self.u)
        m = self.relative.shape[0]
        rx, ry = relative.real, relative.imag
        p1, p2, p3, p4 = self.edge_products
        np.multiply(self.a, rx, out=p1)
        np.multiply(self.b, ry, out=p2)
        np.multiply(self.minus_b, rx, out=p3)  # -b rx
        np.multiply(self.a, ry, out=p4)
        t = self.terms
        fwd_x, fwd_y, rev_x, rev_y = t[:m].real, t[:m].imag, t[m:].real, t[m:].imag
        np.add(p1, p2, out=fwd_x)
        np.add(p3, p4, out=fwd_y)
        np.subtract(p2, p1, out=rev_x)
        np.subtract(p3, p4, out=rev_y)
        if self.scale_term is not None and self.desired is not None:
            shaped = self.scale_term.f(np.sqrt(rx * rx + ry * ry) - self.desired)
            np.multiply(shaped, rx, out=p1)
            np.multiply(shaped, ry, out=p2)
            fwd_x += p1
            fwd_y += p2
            rev_x -= p1
            rev_y -= p2
        return _csr_times(self.gather, t, self.u)

    def begin_step(self, state: FloatArray, direction: FloatArray) -> None:
        """At the start of each step, from its state (3, n, B) and p (2, n, B) or (2, 1, 1):
        the latch of the course backups' ways of turn (guidance.safety.course_turn_signs),
        which the four stages of the step then share, as a node's period shares its
        decision's."""
        if self.safety is None or self.safety.barrier != "course":
            return
        self.turn_signs = course_turn_signs(
            state[:2].transpose(2, 1, 0),
            state[2].T,
            self._courses(direction),
            self.turn_signs.T,
            self.safety,
            self.params.limits,
        ).T

    def _courses(self, direction: FloatArray) -> FloatArray:
        """(B, n) the ENU angle of each agent's p (2, n, B) or (2, 1, 1)."""
        p = np.broadcast_to(direction, (2, self.n, self.flights))
        return np.arctan2(p[1], p[0]).T

    def rates(self, state: FloatArray, direction: FloatArray, out: FloatArray) -> None:
        """(14) under the law: d/dt of the state (3, n, B) into ``out``; keeps the commands.

        direction: (2, n, B) or (2, 1, 1) unit desired direction p. The steps are
        unicycle_command's, on (east, north) pairs held along axis 0: h = (c, s),
        h . x = c x_e + s x_n and h_perp . x = c x_n - s x_e.
        """
        self.formation_term(state)
        u = self.u_parts
        h = self.heading
        np.cos(state[2], out=h[0])
        np.sin(state[2], out=h[1])
        prod = self.products
        term = self.formation
        np.multiply(h, u, out=prod)
        np.add(prod[0], prod[1], out=term[0])
        np.multiply(h, u[::-1], out=prod)
        np.subtract(prod[0], prod[1], out=term[1])
        if self.turn_gain != 1.0:
            term[1] *= self.turn_gain
        saturated = self.params.saturated
        if saturated:
            np.maximum(term, self.term_low, out=term)
            np.minimum(term, self.term_high, out=term)
        command = self.command
        np.multiply(h, direction, out=prod)
        np.add(prod[0], prod[1], out=command[0])
        if direction is not self.direction:
            # p is the same for the four stages of a step: swap its components once.
            self.direction = direction
            self.swapped_direction = np.ascontiguousarray(direction[::-1])
        np.multiply(h, self.swapped_direction, out=prod)
        np.subtract(prod[0], prod[1], out=command[1])
        command *= self.direction_gain
        command += term
        if saturated:
            np.maximum(command, self.command_low, out=command)
            np.minimum(command, self.command_high, out=command)
        if self.safety is not None:
            self._filter(state, command)
        np.multiply(command[0], h, out=out[:2])
        np.copyto(out[2], command[1])

    def _filter(self, state: FloatArray, command: FloatArray) -> None:
        """The safety filter on ``command`` (2, n, B), in place; the others' speeds are
        their previous evaluation's (the first evaluation takes the nominal ones)."""
        if self.safety is None:
            return
        speed = command[0].copy() if self.flown_speed is None else self.flown_speed
        courses = signs = None
        if self.safety.barrier == "course":
            assert self.direction is not None  # set by rates() before the filter
            courses = self._courses(self.direction)
            signs = self.turn_signs.T
        filtered, infeasible = filter_fleet(
            state[:2].transpose(2, 1, 0),
            state[2].T,
            command.transpose(2, 1, 0),
            speed.T,
            self.safety,
            self.params.limits,
            courses,
            signs,
        )
        np.copyto(command, filtered.transpose(2, 1, 0))
        self.flown_speed = command[0].copy()
        self.infeasible = infeasible.T


def _components(z: ComplexArray) -> FloatArray:
    """The real and imaginary parts of ``z`` (n, B) as a (2, n, B) view."""
    return np.moveaxis(z.view(float).reshape(*z.shape, 2), -1, 0)

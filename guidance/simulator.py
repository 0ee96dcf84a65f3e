"""The Dubins unicycle (14) with constraints (15), closed with a formation law.

State: poses (n, 3) [east_m, north_m, yaw_rad] in ENU, yaw from east,
counter-clockwise. Vectorised over agents: no loop over agents inside a step.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from guidance.control_laws import FormationLaw
from guidance.errors import check_shape
from guidance.mission import INTEGRATORS, IntegratorName
from guidance.navigation import DirectionPlan

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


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
    stage (continuous feedback); ode45 is scipy's adaptive RK45 with
    rtol = atol = 1e-6, as the authors' MATLAB runs. Samples every ``step_s``.
    ``progress`` is called with the simulated time after each sample.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    if not (np.isfinite(duration_s) and duration_s > 0 and np.isfinite(step_s) and step_s > 0):
        raise ValueError(f"duration and step must be positive, got {duration_s}, {step_s}")
    x0 = np.array(initial_poses, dtype=float)
    n = law.agent_count
    check_shape("initial_poses", x0.shape, (n, 3))
    steps = round(duration_s / step_s)
    times = np.arange(steps + 1, dtype=float) * step_s
    poses = np.empty((steps + 1, n, 3))
    commands = np.empty((steps + 1, n, 2))
    directions = np.empty((steps + 1, n, 2))
    legs = plan.advance(x0[:, :2], np.zeros(n, dtype=np.int64))

    def rates(state: FloatArray, p: FloatArray) -> FloatArray:
        return unicycle_rates(state, law.commands(state, p))

    def flat_rates(p: FloatArray) -> Callable[[float, FloatArray], FloatArray]:
        return lambda _t, y: rates(y.reshape(n, 3), p).reshape(-1)

    x = x0
    dense: FloatArray | None = None
    if integrator == "ode45" and plan.waypoints_m is None:
        # One adaptive solve over the whole span when p never changes.
        p0 = plan.directions(legs)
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
        p = plan.directions(legs)
        poses[k] = x
        directions[k] = p
        commands[k] = law.commands(x, p)
        if progress is not None:
            progress(float(times[k]))
        if k == steps or dense is not None:
            continue
        if integrator == "rk4":
            k1 = rates(x, p)
            k2 = rates(x + 0.5 * step_s * k1, p)
            k3 = rates(x + 0.5 * step_s * k2, p)
            k4 = rates(x + step_s * k3, p)
            x = x + (step_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        else:
            solution = solve_ivp(
                flat_rates(p), (0.0, step_s), x.reshape(-1), method="RK45", rtol=1e-6, atol=1e-6
            )
            if not solution.success:
                raise RuntimeError(f"ode45 failed at t = {times[k]:.2f} s: {solution.message}")
            x = solution.y[:, -1].reshape(n, 3)
        legs = plan.advance(x[:, :2], legs)
    return SimulationResult(times, poses, commands, directions)

"""The unicycle with the autopilot's lags (ActuatorLag): the batched RK4 against a plain
RK4 of the five-state model written out here, and its limits."""

from __future__ import annotations

import numpy as np
import pytest

from guidance.control_laws import FormationLaw
from guidance.gain_design import design_gains
from guidance.kinematic_run import formation_law
from guidance.mission import Mission
from guidance.navigation import DirectionPlan
from guidance.simulator import ActuatorLag, simulate_batch

LAG = ActuatorLag(
    speed_time_constant_s=2.0, turn_rate_time_constant_s=0.7, max_acceleration_m_s2=0.3
)


def reference_lagged_rk4(
    law: FormationLaw,
    plan: DirectionPlan,
    start: np.ndarray,
    duration_s: float,
    step_s: float,
    lag: ActuatorLag,
) -> np.ndarray:
    """(T, n, 3) poses of [x, y, theta, v, omega]' = [v cos, v sin, omega, lag(v), lag(omega)]
    by classical RK4 with FormationLaw.commands at every stage (constant p)."""
    n = law.agent_count
    p = plan.directions(np.zeros(n, dtype=np.int64))
    x = np.column_stack([start, np.full(n, law.params.speed_m_s), np.zeros(n)])
    a = np.inf if lag.max_acceleration_m_s2 is None else lag.max_acceleration_m_s2

    def rates(s: np.ndarray) -> np.ndarray:
        command = law.commands(s[:, :3], p)
        dv = np.clip((command[:, 0] - s[:, 3]) / lag.speed_time_constant_s, -a, a)
        dw = (command[:, 1] - s[:, 4]) / lag.turn_rate_time_constant_s
        return np.column_stack(
            [s[:, 3] * np.cos(s[:, 2]), s[:, 3] * np.sin(s[:, 2]), s[:, 4], dv, dw]
        )

    steps = round(duration_s / step_s)
    poses = np.empty((steps + 1, n, 3))
    for k in range(steps + 1):
        poses[k] = x[:, :3]
        if k == steps:
            break
        k1 = rates(x)
        k2 = rates(x + 0.5 * step_s * k1)
        k3 = rates(x + 0.5 * step_s * k2)
        k4 = rates(x + step_s * k3)
        x = x + (step_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return poses


@pytest.fixture
def triangle_law(triangle: Mission) -> FormationLaw:
    return formation_law(triangle, design_gains(triangle.formation, triangle.graph))


def test_lagged_batch_equals_the_five_state_rk4(
    triangle: Mission, triangle_law: FormationLaw
) -> None:
    rng = np.random.default_rng(3)
    starts = triangle.initial.poses[None] + rng.normal(size=(3, 6, 3)) * np.array([5, 5, 1.0])
    batch = simulate_batch(triangle_law, triangle.plan, starts, 20.0, 0.05, lag=LAG)
    for b in range(3):
        reference = reference_lagged_rk4(triangle_law, triangle.plan, starts[b], 20.0, 0.05, LAG)
        np.testing.assert_allclose(batch.poses[b], reference, rtol=0, atol=1e-9)


def test_a_lag_changes_the_flight_and_a_tiny_one_hardly(
    triangle: Mission, triangle_law: FormationLaw
) -> None:
    start = triangle.initial.poses[None]
    plain = simulate_batch(triangle_law, triangle.plan, start, 20.0, 0.01).poses
    lagged = simulate_batch(triangle_law, triangle.plan, start, 20.0, 0.01, lag=LAG).poses
    tiny = ActuatorLag(1e-2, 1e-2)
    nearly = simulate_batch(triangle_law, triangle.plan, start, 20.0, 0.01, lag=tiny).poses
    assert np.max(np.abs(lagged[..., :2] - plain[..., :2])) > 2.0
    assert np.max(np.abs(nearly[..., :2] - plain[..., :2])) < 0.2


def test_flown_speed_respects_the_acceleration_limit(
    triangle: Mission, triangle_law: FormationLaw
) -> None:
    step_s = 0.05
    result = simulate_batch(
        triangle_law, triangle.plan, triangle.initial.poses[None], 30.0, step_s, lag=LAG
    )
    speed = np.linalg.norm(np.diff(result.poses[0, :, :, :2], axis=0), axis=-1) / step_s
    acceleration = np.diff(speed, axis=0) / step_s
    assert np.max(np.abs(acceleration)) <= LAG.max_acceleration_m_s2 * 1.05  # chord vs arc
    # The law asked for more than the ramp allows at some time.
    commanded = np.abs(np.diff(result.commands[0, :, :, 0], axis=0)) / step_s
    assert np.max(commanded) > 2 * LAG.max_acceleration_m_s2


@pytest.mark.parametrize(
    ("speed", "turn", "accel"),
    [(0.0, 1.0, None), (1.0, -1.0, None), (1.0, 1.0, 0.0), (np.nan, 1.0, None)],
)
def test_bad_lags_are_refused(speed: float, turn: float, accel: float | None) -> None:
    with pytest.raises(ValueError, match="must be positive"):
        ActuatorLag(speed, turn, accel)

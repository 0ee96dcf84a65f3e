"""The batched simulator: a flight of a batch is that flight alone, and the RK4 of before."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import guidance.simulator as simulator_module
from guidance.control_laws import FormationLaw
from guidance.errors import ShapeError
from guidance.gain_design import design_gains
from guidance.kinematic_run import formation_law
from guidance.mission import Mission
from guidance.navigation import DirectionPlan
from guidance.simulator import simulate, simulate_batch, unicycle_rates

ROUTE = DirectionPlan.route([[0.0, 0.0], [100.0, 0.0], [100.0, 300.0]])


def reference_rk4(
    law: FormationLaw, plan: DirectionPlan, start: np.ndarray, duration_s: float, step_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """simulate's RK4 as it was before the batch: FormationLaw.commands at every stage."""
    n = law.agent_count
    steps = round(duration_s / step_s)
    poses = np.empty((steps + 1, n, 3))
    commands = np.empty((steps + 1, n, 2))
    legs = plan.advance(start[:, :2], np.zeros(n, dtype=np.int64))

    def rates(state: np.ndarray, p: np.ndarray) -> np.ndarray:
        return unicycle_rates(state, law.commands(state, p))

    x = start
    for k in range(steps + 1):
        p = plan.directions(legs)
        poses[k] = x
        commands[k] = law.commands(x, p)
        if k == steps:
            break
        k1 = rates(x, p)
        k2 = rates(x + 0.5 * step_s * k1, p)
        k3 = rates(x + 0.5 * step_s * k2, p)
        k4 = rates(x + step_s * k3, p)
        x = x + (step_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        legs = plan.advance(x[:, :2], legs)
    return poses, commands


@pytest.fixture
def triangle_law(triangle: Mission) -> FormationLaw:
    return formation_law(triangle, design_gains(triangle.formation, triangle.graph))


def starts(mission: Mission, flights: int, seed: int) -> np.ndarray:
    """(B, n, 3) starts scattered around the mission's own."""
    rng = np.random.default_rng(seed)
    spread = rng.normal(size=(flights, mission.agent_count, 3)) * np.array([5.0, 5.0, 1.0])
    return np.asarray(mission.initial.poses[None] + spread)


# Free scale (law (2)) and fixed scale (law (9)), saturated; and the unsaturated (20).
@pytest.mark.parametrize("saturated", [True, False])
def test_each_flight_of_a_batch_is_that_flight_alone(
    paper_mission: Mission, saturated: bool
) -> None:
    m = paper_mission
    law = formation_law(m, design_gains(m.formation, m.graph, norm_bound=m.norm_bound))
    law = FormationLaw(law.gains, replace(law.params, saturated=saturated), law.edge_distances_m)
    flights = 4
    x0 = starts(m, flights, seed=1)
    scales = np.array([1.0, 0.5, 1.7, 0.9])
    speeds = np.array([4.0, 3.6, 4.4, 4.1])
    batch = simulate_batch(law, ROUTE, x0, 40.0, 0.05, gain_scales=scales, speeds_m_s=speeds)
    assert batch.poses.shape == (flights, 801, m.agent_count, 3)
    for b in range(flights):
        alone_law = FormationLaw(
            law.gains.scaled(scales[b]),
            replace(law.params, speed_m_s=speeds[b]),
            law.edge_distances_m,
        )
        alone = simulate(alone_law, ROUTE, x0[b], 40.0, 0.05)
        flight = batch.flight(b)
        np.testing.assert_allclose(flight.poses, alone.poses, rtol=0, atol=1e-12)
        np.testing.assert_allclose(flight.commands, alone.commands, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(flight.directions, alone.directions)
    # The route was flown: some agents reached the second leg (so legs are tracked per flight).
    assert np.any(batch.directions[:, -1, :, 1] == 1.0)


@pytest.mark.parametrize("plan", [None, ROUTE], ids=["constant", "route"])
def test_rk4_is_the_rk4_on_formation_law_commands(
    paper_mission: Mission, plan: DirectionPlan | None
) -> None:
    # The batch restates the law for speed; this is what it must reproduce.
    m = paper_mission
    law = formation_law(m, design_gains(m.formation, m.graph, norm_bound=m.norm_bound))
    flown = m.plan if plan is None else plan
    result = simulate(law, flown, m.initial.poses, 40.0, 0.05)
    poses, commands = reference_rk4(law, flown, m.initial.poses, 40.0, 0.05)
    np.testing.assert_allclose(result.poses, poses, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.commands, commands, rtol=0, atol=1e-12)


def test_formation_law_commands_take_a_batch(triangle: Mission, triangle_law: FormationLaw) -> None:
    # Was: a (1000, 6, 3) array of poses raised ShapeError.
    poses = starts(triangle, 1000, seed=2)
    directions = np.tile([1.0, 0.0], (1000, 6, 1))
    commands = triangle_law.commands(poses, directions)
    assert commands.shape == (1000, 6, 2)
    for b in (0, 517, 999):
        np.testing.assert_array_equal(commands[b], triangle_law.commands(poses[b], directions[b]))
    nested = triangle_law.commands(poses.reshape(10, 100, 6, 3), directions.reshape(10, 100, 6, 2))
    np.testing.assert_array_equal(nested.reshape(1000, 6, 2), commands)


def test_formation_law_refuses_mismatched_batches(triangle_law: FormationLaw) -> None:
    with pytest.raises(ShapeError, match=r"poses: expected shape \(\.\.\., 6, 3\)"):
        triangle_law.commands(np.zeros((4, 5, 3)), np.zeros((4, 5, 2)))
    with pytest.raises(ShapeError, match=r"directions: expected shape \(4, 6, 2\)"):
        triangle_law.commands(np.zeros((4, 6, 3)), np.zeros((6, 2)))


def test_a_thinned_history_is_the_full_one_every_kth_sample(
    triangle: Mission, triangle_law: FormationLaw
) -> None:
    x0 = starts(triangle, 3, seed=3)
    full = simulate_batch(triangle_law, triangle.plan, x0, 10.1, 0.05)
    thin = simulate_batch(triangle_law, triangle.plan, x0, 10.1, 0.05, sample_every_steps=20)
    # Every 20th step and the last (step 202).
    kept = [*range(0, 203, 20), 202]
    np.testing.assert_allclose(thin.times_s, np.array(kept) * 0.05)
    np.testing.assert_array_equal(thin.poses, full.poses[:, kept])
    np.testing.assert_array_equal(thin.commands, full.commands[:, kept])


def test_progress_is_reported_at_each_sample(triangle: Mission, triangle_law: FormationLaw) -> None:
    seen: list[float] = []
    simulate_batch(
        triangle_law, triangle.plan, starts(triangle, 2, 4), 1.0, 0.1,
        sample_every_steps=5, progress=seen.append,
    )  # fmt: skip
    assert seen == pytest.approx([0.0, 0.5, 1.0])


def test_bad_batch_inputs_are_refused(triangle: Mission, triangle_law: FormationLaw) -> None:
    plan, x0 = triangle.plan, starts(triangle, 3, seed=5)
    with pytest.raises(ShapeError, match=r"initial_poses: expected shape \(\*, 6, 3\)"):
        simulate_batch(triangle_law, plan, x0[0], 1.0, 0.1)
    with pytest.raises(ShapeError, match="at least one flight"):
        simulate_batch(triangle_law, plan, x0[:0], 1.0, 0.1)
    with pytest.raises(ShapeError, match=r"gain_scales: expected shape \(3\), got \(2,\)"):
        simulate_batch(triangle_law, plan, x0, 1.0, 0.1, gain_scales=[1.0, 2.0])
    with pytest.raises(ValueError, match="speeds_m_s must be positive"):
        simulate_batch(triangle_law, plan, x0, 1.0, 0.1, speeds_m_s=[4.0, -1.0, 4.0])
    with pytest.raises(ValueError, match="sample_every_steps must be a positive integer"):
        simulate_batch(triangle_law, plan, x0, 1.0, 0.1, sample_every_steps=0)
    with pytest.raises(ValueError, match="duration and step must be positive"):
        simulate_batch(triangle_law, plan, x0, 1.0, 0.0)
    bad = x0.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="initial_poses must be finite"):
        simulate_batch(triangle_law, plan, bad, 1.0, 0.1)


def test_the_public_sparse_operator_gives_the_private_kernels_numbers(
    triangle: Mission, triangle_law: FormationLaw, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The batch calls scipy's private CSR kernel when it exists; without it (a scipy that
    # moved it) it falls back to csr_matrix @, the same kernel, so the same numbers.
    x0 = starts(triangle, 3, seed=5)
    fast = simulate_batch(triangle_law, triangle.plan, x0, 10.0, 0.05)
    monkeypatch.setattr(simulator_module, "_CSR_MATVECS", None)
    public = simulate_batch(triangle_law, triangle.plan, x0, 10.0, 0.05)
    np.testing.assert_array_equal(public.poses, fast.poses)
    np.testing.assert_array_equal(public.commands, fast.commands)


@pytest.mark.parametrize("scaled", [False, True], ids=["gains-in-gather", "per-flight-scales"])
def test_the_batch_formation_term_is_formation_laws_bit_for_bit(
    paper_mission: Mission, scaled: bool
) -> None:
    # The batch sums edges as complex numbers in scipy's CSR kernel, with the gains in the
    # gather; this holds it to the real arithmetic of edge_terms and np.add.at exactly
    # (a fused multiply-add, as numpy's AVX-512 complex product uses, would break it).
    m = paper_mission
    law = formation_law(m, design_gains(m.formation, m.graph, norm_bound=m.norm_bound))
    poses = starts(m, 5, seed=7) * np.array([40.0, 40.0, 1.0])
    scales = np.array([1.0, 0.5, 1.7, 0.9, 1.3]) if scaled else None
    loop = simulator_module._ClosedLoop(law, 5, scales, None)
    u = loop.formation_term(np.ascontiguousarray(poses.transpose(2, 1, 0)))
    for b in range(5):
        alone = law if scales is None else replace(law, gains=law.gains.scaled(scales[b]))
        expected = alone.formation_term(poses[b, :, :2])
        np.testing.assert_array_equal(u[:, b].real, expected[:, 0])
        np.testing.assert_array_equal(u[:, b].imag, expected[:, 1])

"""The Dubins-unicycle simulator and the paper's four runs."""

from __future__ import annotations

import numpy as np
import pytest

from guidance.control_laws import FormationLaw
from guidance.gain_design import design_gains
from guidance.kinematic_run import evaluate, run_kinematic
from guidance.mission import Mission, formation_law
from guidance.navigation import DirectionPlan
from guidance.simulator import simulate, unicycle_rates


def test_unicycle_rates_are_14() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, np.pi / 2]])
    rates = unicycle_rates(poses, np.array([[3.0, 0.1], [4.0, -0.2]]))
    np.testing.assert_allclose(rates, [[3.0, 0.0, 0.1], [0.0, 4.0, -0.2]], atol=1e-12)


@pytest.mark.parametrize("integrator", ["rk4", "ode45"])
def test_the_relative_equilibrium_27_is_kept(triangle: Mission, integrator: str) -> None:
    # Starting in formation along p: q(t) = q* + t c p, h(t) = p.
    design = design_gains(triangle.formation, triangle.graph)
    law = formation_law(triangle, design)
    start = np.column_stack([triangle.formation.positions_m, np.zeros(6)])
    result = simulate(law, DirectionPlan.constant([1.0, 0.0]), start, 20.0, 0.1, integrator)  # type: ignore[arg-type]
    expected = triangle.formation.positions_m + np.array([20.0 * 4.0, 0.0])
    np.testing.assert_allclose(result.poses[-1, :, :2], expected, atol=1e-5)
    # RK4 keeps the equilibrium to rounding; ode45 (rtol = atol = 1e-6 per step) drifts by
    # its tolerance over the run: 2.4e-6 rad with scipy 1.17.1 here.
    heading_atol = 1e-12 if integrator == "rk4" else 1e-5
    np.testing.assert_allclose(result.poses[-1, :, 2], 0.0, atol=heading_atol)


def test_the_four_paper_runs_converge(paper_mission: Mission) -> None:
    m = paper_mission
    run = run_kinematic(m, design_gains(m.formation, m.graph, norm_bound=m.norm_bound))
    metrics = run.metrics
    assert metrics.convergence_time_s is not None
    assert metrics.convergence_time_s < m.duration_s
    assert metrics.formation_error_fraction < 0.01
    assert metrics.max_heading_error_deg < 1.0
    assert metrics.max_speed_error_fraction < 0.01
    if m.scale_term is not None:
        # Fixed scale: every edge reaches its own desired length within 1 %.
        assert metrics.max_edge_length_error_fraction < 0.01
        assert metrics.fitted_scale == pytest.approx(1.0)


def test_commanded_values_respect_15_throughout(grid: Mission) -> None:
    run = run_kinematic(grid, design_gains(grid.formation, grid.graph))
    v, omega = run.result.commands[..., 0], run.result.commands[..., 1]
    lim = grid.law.limits
    assert v.min() >= lim.v_min_m_s and v.max() <= lim.v_max_m_s
    assert np.abs(omega).max() <= lim.omega_max_rad_s
    # The limits are actually reached in the transient, so the check can fail.
    assert np.isclose(v.min(), lim.v_min_m_s)
    assert np.isclose(np.abs(omega).max(), lim.omega_max_rad_s)
    # And the unicycle moved at the commanded speed: displacement per step <= v_max dt.
    step = np.linalg.norm(np.diff(run.result.poses[..., :2], axis=0), axis=-1)
    assert step.max() <= lim.v_max_m_s * grid.step_s * (1 + 1e-9)


def test_rk4_and_ode45_agree(triangle: Mission) -> None:
    design = design_gains(triangle.formation, triangle.graph)
    law = formation_law(triangle, design)
    plan, start = triangle.plan, triangle.initial.poses
    rk4 = simulate(law, plan, start, 40.0, 0.02, "rk4")
    ode45 = simulate(law, plan, start, 40.0, 0.02, "ode45")
    np.testing.assert_allclose(rk4.poses[-1, :, :2], ode45.poses[-1, :, :2], atol=0.05)


def test_a_route_turns_the_formation_onto_each_leg(triangle: Mission) -> None:
    design = design_gains(triangle.formation, triangle.graph)
    law = formation_law(triangle, design)
    plan = DirectionPlan.route([[0.0, 0.0], [200.0, 0.0], [200.0, 300.0]])
    result = simulate(law, plan, triangle.initial.poses, 200.0, 0.05)
    # First leg east, then north: every agent ends on the second leg heading north.
    np.testing.assert_allclose(result.directions[-1], np.tile([0.0, 1.0], (6, 1)), atol=1e-12)
    np.testing.assert_allclose(result.poses[-1, :, 2], np.pi / 2, atol=np.deg2rad(1.0))
    metrics, _ = evaluate(triangle, result)
    assert metrics.formation_error_fraction < 0.01


def test_bad_simulation_inputs_are_refused(triangle: Mission) -> None:
    law = FormationLaw(design_gains(triangle.formation, triangle.graph).gains, triangle.law)
    with pytest.raises(ValueError, match=r"initial_poses: expected shape \(6, 3\)"):
        simulate(law, triangle.plan, np.zeros((5, 3)), 1.0, 0.1)
    with pytest.raises(ValueError, match="integrator"):
        simulate(law, triangle.plan, triangle.initial.poses, 1.0, 0.1, "euler")  # type: ignore[arg-type]

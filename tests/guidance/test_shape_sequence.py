"""Shape sequences: load-time checks, the stage clock, the blend, limits and a flight."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from guidance.control_laws import DubinsLimits, LawParameters, OrientationTerm
from guidance.errors import GainDesignError, MissionError
from guidance.gain_cache import stage_designs
from guidance.gain_design import design_gains
from guidance.gain_record import GainDesign
from guidance.metrics import fit_formation, orientation_error_rad
from guidance.mission import Mission, load_mission, sequence_law
from guidance.shape_flight import SequenceRun, simulate_sequence
from guidance.shape_sequence import (
    SequenceLaw,
    StageClock,
    sequence_agent_command,
    smoothstep,
)
from tests.conftest import MISSIONS_DIR

SHAPES = MISSIONS_DIR / "j3cub-triangle-shapes.yaml"


def _design(mission: Mission, _cache: Path) -> GainDesign:
    return design_gains(mission.formation, mission.graph, norm_bound=mission.norm_bound)


@pytest.fixture(scope="module")
def shapes() -> Mission:
    return load_mission(SHAPES)


@pytest.fixture(scope="module")
def law(shapes: Mission) -> SequenceLaw:
    return sequence_law(shapes, stage_designs(shapes, Path("unused"), _design))


@pytest.fixture(scope="module")
def flown(shapes: Mission, law: SequenceLaw) -> SequenceRun:
    return simulate_sequence(law, shapes.plan, shapes.initial.poses, shapes.duration_s, 0.1)


def test_the_shapes_mission_loads(shapes: Mission) -> None:
    sequence = shapes.shape_sequence
    assert sequence is not None
    assert [s.name for s in sequence.stages] == ["initial", "chevron", "column-of-pairs"]
    assert sequence.stages[1].start_time_s == 100.0
    assert sequence.stages[2].start_waypoint == 1
    assert sequence.transition_s == 20.0


def _data() -> dict[str, Any]:
    data = yaml.safe_load(SHAPES.read_text())
    assert isinstance(data, dict)
    return data


def _load(tmp_path: Path, data: dict[str, Any]) -> Mission:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_mission(path)


CHEVRON = r"shape_sequence\.stages\[0\] \('chevron'\)"
COLUMN = r"shape_sequence\.stages\[1\] \('column-of-pairs'\)"


@pytest.mark.parametrize(
    ("stage", "change", "match"),
    [
        # The run ends at 400 s: no UAV's clock reaches 500 s.
        (0, {"start": {"time_s": 500.0}}, CHEVRON + r"\.start\.time_s: 500 s: no UAV's clock"),
        # The route's inner waypoints are 1 only: waypoint 2 (the last) starts no leg.
        (1, {"start": {"waypoint": 2}}, COLUMN + r"\.start\.waypoint: waypoint 2 is never reached"),
        (0, {"start": {"time_s": 10.0, "waypoint": 1}}, CHEVRON + r"\.start: give exactly one"),
        (0, {"positions_m": [[0, 0], [1, 1]]}, CHEVRON + r"\.positions_m: expected 6 positions"),
        # A line abreast is collinear: Theorem 1's kernel cannot be had.
        (
            0,
            {"positions_m": [[0, y] for y in (-250, -150, -50, 50, 150, 250)]},
            CHEVRON + r"\.positions_m: a collinear formation",
        ),
        (0, {"start": {"time_s": 100.0, "at": 1}}, r"shape_sequence\.stages\[0\]\.start\.at"),
    ],
)
def test_bad_stages_are_named(
    tmp_path: Path, stage: int, change: dict[str, Any], match: str
) -> None:
    data = _data()
    data["shape_sequence"]["stages"][stage].update(change)
    with pytest.raises(MissionError, match=r"bad\.yaml: " + match):
        _load(tmp_path, data)


def test_a_waypoint_start_without_a_route_is_never_met(tmp_path: Path) -> None:
    data = _data()
    del data["guidance"]["waypoints_m"]
    data["guidance"]["heading_deg"] = 90.0
    with pytest.raises(MissionError, match=COLUMN + r".*never reached.*no route"):
        _load(tmp_path, data)


def test_stages_start_in_order(tmp_path: Path) -> None:
    data = _data()
    stages = data["shape_sequence"]["stages"]
    stages[1]["start"] = {"time_s": 50.0}
    with pytest.raises(MissionError, match=COLUMN + r"\.start\.time_s: 50 s is not after"):
        _load(tmp_path, data)


def test_a_stage_whose_gains_cannot_be_designed_is_named(shapes: Mission) -> None:
    def design(mission: Mission, cache: Path) -> GainDesign:
        if mission.formation is shapes.shape_sequence.stages[2].formation:  # type: ignore[union-attr]
            raise GainDesignError("the SDP is infeasible")
        return _design(mission, cache)

    with pytest.raises(MissionError, match=COLUMN + r": no gains can be designed: the SDP"):
        stage_designs(shapes, Path("unused"), design)


def test_stage_clock_starts_time_stages_at_their_time_and_waypoint_stages_per_agent(
    shapes: Mission,
) -> None:
    assert shapes.shape_sequence is not None
    clock = StageClock(shapes.shape_sequence, 3)
    clock.update(99.0, [1, 1, 1])  # on the second leg already, but stage 1 has not begun
    assert np.isnan(clock.started_s[1:]).all()
    clock.update(100.35, [0, 0, 0])  # a late tick still starts at 100 s for everyone
    np.testing.assert_array_equal(clock.started_s[1], [100.0, 100.0, 100.0])
    clock.update(180.0, [1, 0, 0])
    np.testing.assert_array_equal(clock.started_s[2], [180.0, np.nan, np.nan])
    b = clock.progress(190.0)
    np.testing.assert_allclose(b[2], [smoothstep(0.5), 0.0, 0.0])
    np.testing.assert_allclose(b[1], [1.0, 1.0, 1.0])


def test_smoothstep_is_c1_from_0_to_1() -> None:
    np.testing.assert_allclose(smoothstep([-1.0, 0.0, 0.5, 1.0, 2.0]), [0, 0, 0.5, 1, 1])
    h = 1e-6
    slope = (smoothstep([h, 1.0]) - smoothstep([0.0, 1.0 - h])) / h
    np.testing.assert_allclose(slope, [0.0, 0.0], atol=1e-5)


def test_the_blend_is_exactly_each_stage_at_its_ends(shapes: Mission, law: SequenceLaw) -> None:
    rng = np.random.default_rng(5)
    n = law.agent_count
    poses = np.column_stack([rng.uniform(-300, 300, (n, 2)), rng.uniform(-3, 3, n)])
    p = np.tile([0.0, 1.0], (n, 1))
    for s, stage_law in enumerate(law.laws):
        progress = np.zeros((3, n))
        progress[: s + 1] = 1.0
        np.testing.assert_array_equal(
            law.commands(poses, p, progress), stage_law.commands(poses, p)
        )


def test_on_board_blend_equals_the_vectorised_one(law: SequenceLaw) -> None:
    rng = np.random.default_rng(9)
    n = law.agent_count
    poses = np.column_stack([rng.uniform(-300, 300, (n, 2)), rng.uniform(-3, 3, n)])
    angles = rng.uniform(-np.pi, np.pi, n)
    p = np.column_stack([np.cos(angles), np.sin(angles)])
    progress = np.vstack([np.ones(n), rng.uniform(0, 1, n), rng.uniform(0, 1, n)])
    expected = law.commands(poses, p, progress)
    for i in range(n):
        angle = rng.uniform(-np.pi, np.pi)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        gains = [stage.agent_gains(i) for stage in law.laws]
        rel = (poses[list(gains[0].neighbours), :2] - poses[i, :2]) @ rot
        heading = np.array([np.cos(poses[i, 2]), np.sin(poses[i, 2])]) @ rot
        v, omega = sequence_agent_command(
            rel, heading, p[i] @ rot, gains, progress[:, i], law.params
        )
        assert (v, omega) == pytest.approx(tuple(expected[i]), abs=1e-9)


def test_commands_stay_within_the_limits_through_any_blend(law: SequenceLaw) -> None:
    limits: DubinsLimits = law.params.limits
    rng = np.random.default_rng(11)
    n = law.agent_count
    for _ in range(200):
        poses = np.column_stack([rng.uniform(-3e3, 3e3, (n, 2)), rng.uniform(-4, 4, n)])
        angles = rng.uniform(-np.pi, np.pi, n)
        p = np.column_stack([np.cos(angles), np.sin(angles)])
        progress = np.vstack([np.ones(n), rng.uniform(0, 1, (2, n))])
        c = law.commands(poses, p, progress)
        assert np.all((c[:, 0] >= limits.v_min_m_s) & (c[:, 0] <= limits.v_max_m_s))
        assert np.all(np.abs(c[:, 1]) <= limits.omega_max_rad_s)


def test_laws_share_one_parameter_set(law: SequenceLaw) -> None:
    assert isinstance(law.params, LawParameters)
    assert law.params.orientation == OrientationTerm(0.05)
    assert all(stage.params is law.params for stage in law.laws)


def test_the_formation_changes_smoothly_and_reaches_each_stage(
    shapes: Mission, flown: SequenceRun
) -> None:
    run = flown
    r = run.result
    assert shapes.shape_sequence is not None
    stages = shapes.shape_sequence.stages
    t = r.times_s

    def error(stage: int, at_s: float) -> tuple[float, float]:
        k = int(np.argmin(np.abs(t - at_s)))
        fit = fit_formation(r.poses[k, :, :2], stages[stage].formation, False)
        oe = orientation_error_rad(r.poses[k, :, :2], stages[stage].formation, r.directions[k])
        return float(fit.relative_error[0]), float(np.rad2deg(abs(oe[0])))

    assert error(0, 99.0)[0] < 0.01
    chevron = error(1, 190.0)
    assert chevron[0] < 0.02 and chevron[1] < 1.0
    column = error(2, 399.0)
    assert column[0] < 0.01 and column[1] < 1.0
    # The time-started change moves every command by at most 0.1 m/s and 1e-3 rad/s per
    # 0.1 s step (the limits span 14 m/s and 0.3 rad/s): no jump.
    window = (t[:-1] >= 99.0) & (t[:-1] < 125.0)
    steps = np.abs(np.diff(r.commands, axis=0))[window]
    assert steps[..., 0].max() < 0.1
    assert steps[..., 1].max() < 1e-3
    np.testing.assert_array_equal(run.started_s[1], np.full(6, 100.0))
    assert np.all((run.started_s[2] > 190.0) & (run.started_s[2] < 210.0))


def test_single_formation_tools_refuse_a_sequence(shapes: Mission) -> None:
    # formation sim would otherwise fly the first formation only, silently.
    from guidance.kinematic_run import run_kinematic

    with pytest.raises(MissionError, match=r"shape_sequence: formation sim flies one formation"):
        run_kinematic(shapes, _design(shapes, Path("unused")))


def test_run_metrics_judge_each_stage_against_its_own_formation(
    shapes: Mission, flown: SequenceRun
) -> None:
    # Regression: mission_run_metrics fitted the first formation (the triangle) to the whole
    # flight, so a sequence that ends held as a column of pairs scored as unconverged.
    from guidance.metrics import mission_run_metrics, stages_in_force

    run = flown
    r = run.result
    stages = stages_in_force(shapes, r.times_s, r.directions, r.poses[..., :2])
    # The stage in force switches where the first agent starts it, as on board.
    first_start = np.nanmin(run.started_s, axis=1)
    for s in range(3):
        expected = np.nonzero(r.times_s >= first_start[s] - 1e-9)[0]
        assert int(np.nonzero(stages >= s)[0][0]) == int(expected[0]), s
    metrics, fit = mission_run_metrics(shapes, r.times_s, r.poses, r.commands[..., 0], r.directions)
    assert metrics.formation_error_fraction < 0.01
    assert metrics.convergence_time_s is not None and metrics.convergence_time_s > first_start[2]
    assert metrics.max_edge_length_error_fraction < 0.02
    # Before the first change, the triangle; the fit of a sample is its stage's fit.
    k = int(np.argmin(np.abs(r.times_s - 99.0)))
    single = fit_formation(r.poses[k, :, :2], shapes.formation, True)
    assert fit.error_m[k] == pytest.approx(float(single.error_m[0]))
    # Judged against the triangle, the final column of pairs is far off.
    assert fit_formation(r.poses[-1, :, :2], shapes.formation, True).relative_error[0] > 0.1

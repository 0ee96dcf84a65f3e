"""How far a run is from the desired formation, heading and speed.

The formation error is the RMS residual of the best similarity fit of the
desired formation to the agents' positions: rotation and translation, and
scale too for the free-scale law, found in closed form (Procrustes) with
positions as complex numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.errors import check_shape
from guidance.formation import Formation
from guidance.frames import wrap_angle_rad
from guidance.graph import SensingGraph
from guidance.mission import Mission
from guidance.navigation import follow_along
from guidance.shape_sequence import StageClock

FloatArray = NDArray[np.float64]

CONVERGENCE_FRACTION = 0.01
"""A run has converged when the formation error stays below this fraction of its size."""


@dataclass(frozen=True, eq=False)
class FormationFit:
    """The similarity fit of the desired formation to positions, for each sample."""

    error_m: FloatArray
    """(T,) RMS distance of the agents from the fitted formation, m."""
    scale: FloatArray
    """(T,) fitted scale (1 when the scale is fixed)."""
    size_m: FloatArray
    """(T,) size of the fitted formation (RMS radius), m."""
    rotation_rad: FloatArray | None = None
    """(T,) rotation of the fitted formation relative to q* as given (ENU, CCW), rad."""

    @property
    def relative_error(self) -> FloatArray:
        """(T,) error as a fraction of the fitted formation's size."""
        return np.asarray(self.error_m / np.maximum(self.size_m, 1e-12))


def fit_formation(positions_m: ArrayLike, formation: Formation, fit_scale: bool) -> FormationFit:
    """Fit ``formation`` to positions (T, n, 2) or (n, 2) up to rotation, translation (, scale)."""
    q = np.asarray(positions_m, dtype=float)
    if q.ndim == 2:
        q = q[None]
    check_shape("positions_m", q.shape, (None, formation.agent_count, 2))
    z = q[..., 0] + 1j * q[..., 1]
    z = z - z.mean(axis=1, keepdims=True)
    ref = formation.complex_positions()
    ref = ref - ref.mean()
    cross = z @ np.conj(ref)  # (T,)
    ref_norm2 = float(np.sum(np.abs(ref) ** 2))
    if fit_scale:
        alpha = cross / ref_norm2
    else:
        alpha = np.exp(1j * np.angle(cross))
    residual = z - alpha[:, None] * ref[None, :]
    error = np.sqrt(np.mean(np.abs(residual) ** 2, axis=1))
    scale = np.abs(alpha)
    return FormationFit(error, scale, scale * formation.size_m(), np.angle(alpha))


def orientation_error_rad(
    positions_m: ArrayLike, formation: Formation, directions: ArrayLike
) -> FloatArray:
    """(T,) rotation of the best-fit formation relative to R(p) q*, wrapped to [-pi, pi).

    positions_m: (T, n, 2) ENU; formation: q* in the formation frame (+x along p);
    directions: (T, n, 2) each agent's unit p (ENU), or (T, 2); for one sample of
    positions (n, 2), (n, 2) or (2,). Where the agents' p
    differ (an agent past a corner before the others) their mean direction is used.
    The fit rotates q* by phi; the oriented formation is q* rotated by the angle of p.
    """
    q = np.asarray(positions_m, dtype=float)
    p = np.asarray(directions, dtype=float)
    if q.ndim == 2:
        # One sample: (n, 2) positions with (n, 2) or (2,) directions.
        q, p = q[None], p[None]
    if p.ndim == q.ndim:
        p = p.mean(axis=-2)
    p = p.reshape(q.shape[0], 2)
    fit = fit_formation(q, formation, fit_scale=True)
    rotation = fit.rotation_rad if fit.rotation_rad is not None else np.zeros(q.shape[0])
    return wrap_angle_rad(rotation - np.arctan2(p[:, 1], p[:, 0]))


def convergence_time_s(
    times_s: ArrayLike, relative_error: ArrayLike, fraction: float = CONVERGENCE_FRACTION
) -> float | None:
    """The first time after which the relative error stays below ``fraction``; None if never."""
    t = np.asarray(times_s, dtype=float)
    e = np.asarray(relative_error, dtype=float)
    above = np.nonzero(~(e < fraction))[0]
    if above.size == 0:
        return float(t[0])
    last = int(above[-1])
    return None if last == t.size - 1 else float(t[last + 1])


def heading_error_rad(yaw_rad: ArrayLike, directions: ArrayLike) -> FloatArray:
    """(T, n) heading minus the desired direction's angle, wrapped to [-pi, pi)."""
    p = np.asarray(directions, dtype=float)
    return wrap_angle_rad(np.asarray(yaw_rad) - np.arctan2(p[..., 1], p[..., 0]))


def neighbour_distances_m(positions_m: ArrayLike, graph: SensingGraph) -> FloatArray:
    """(T, m) distance across each graph edge, m."""
    q = np.asarray(positions_m, dtype=float)
    e = np.asarray(graph.edges, dtype=np.int64).reshape(-1, 2)
    return np.asarray(np.linalg.norm(q[..., e[:, 1], :] - q[..., e[:, 0], :], axis=-1))


@dataclass(frozen=True)
class ClosestApproach:
    """The least horizontal distance between two agents over a flight's samples."""

    distance_m: float
    sample: int
    """Index of the sample it is at."""
    agents: tuple[int, int]
    """The two agents, the lower index first."""


def closest_approach(positions_m: ArrayLike) -> ClosestApproach | None:
    """Of positions (T, n, 2), m; samples with a NaN position are skipped for that agent.
    None when no sample holds two agents. One agent against the later ones at a time, so
    that a long flight of many aircraft needs no (T, n, n) array."""
    q = np.asarray(positions_m, dtype=float)
    check_shape("positions_m", q.shape, (None, None, 2))
    best: ClosestApproach | None = None
    for i in range(q.shape[1] - 1):
        gaps = np.linalg.norm(q[:, i + 1 :] - q[:, i : i + 1], axis=-1)  # (T, n - i - 1)
        gaps = np.where(np.isnan(gaps), np.inf, gaps)
        k = int(np.argmin(gaps))
        if np.isfinite(gaps.flat[k]) and (best is None or gaps.flat[k] < best.distance_m):
            sample, j = divmod(k, gaps.shape[1])
            best = ClosestApproach(float(gaps.flat[k]), sample, (i, i + 1 + j))
    return best


@dataclass(frozen=True)
class RunMetrics:
    """The numbers a run is judged by; all taken at the final sample unless named otherwise."""

    duration_s: float
    """Length of the run, s."""
    formation_size_m: float
    """Size (RMS radius) of the fitted formation at the end, m."""
    formation_error_m: float
    """Formation error at the end, m."""
    formation_error_fraction: float
    """Formation error at the end as a fraction of the size."""
    fitted_scale: float
    """Scale of the achieved formation relative to the desired one (1 if fixed)."""
    convergence_time_s: float | None
    """When the error fell and stayed below 1 % of the size; None if it did not."""
    max_heading_error_deg: float
    """Largest |heading - direction of p| over agents, deg."""
    max_speed_error_fraction: float
    """Largest |v - c| / c over agents."""
    max_edge_length_error_fraction: float
    """Largest |d_ij - d*_ij| / d*_ij over edges, against the fitted scale's d*."""
    mean_edge_length_m: float
    """Mean distance across the graph's edges, m."""

    def as_dict(self) -> dict[str, float | None]:
        """Plain dictionary for metrics.json."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def fit_stages(
    positions_m: ArrayLike,
    formations: tuple[Formation, ...],
    stages: ArrayLike,
    fit_scale: bool,
) -> FormationFit:
    """fit_formation of each sample (T, n, 2) against the formation of its stage (T,):
    sample k is fitted to ``formations[stages[k]]``."""
    q = np.asarray(positions_m, dtype=float)
    stage = np.asarray(stages, dtype=np.int64)
    check_shape("stages", stage.shape, (q.shape[0],))
    error, scale, size, rotation = (np.empty(q.shape[0]) for _ in range(4))
    for s in np.unique(stage):
        rows = stage == s
        fit = fit_formation(q[rows], formations[int(s)], fit_scale)
        error[rows], scale[rows], size[rows] = fit.error_m, fit.scale, fit.size_m
        rotation[rows] = fit.rotation_rad if fit.rotation_rad is not None else 0.0
    return FormationFit(error, scale, size, rotation)


def stages_in_force(
    mission: Mission, clock_s: ArrayLike, directions: ArrayLike, positions_m: ArrayLike
) -> NDArray[np.int64]:
    """(T,) the stage of the mission's shape_sequence in force at each sample (0 without
    one): the latest stage some agent has started, its start decided as on board
    (guidance.shape_sequence.StageClock: a time on the agents' clock ``clock_s`` (T,), or
    taking the leg from a waypoint, the legs followed along ``positions_m`` (T, n, 2)).
    ``directions`` (T, n, 2) gives T."""
    t = np.asarray(clock_s, dtype=float)
    count = np.asarray(directions).shape[0]
    check_shape("clock_s", t.shape, (count,))
    sequence = mission.shape_sequence
    if sequence is None:
        return np.zeros(count, dtype=np.int64)
    _, legs = follow_along(mission.plan, positions_m)
    clock = StageClock(sequence, mission.agent_count)
    stages = np.empty(count, dtype=np.int64)
    for k in range(count):
        clock.update(float(t[k]), legs[k])
        started = np.any(clock.started_s <= t[k] + 1e-9, axis=1)  # (S,)
        stages[k] = int(np.nonzero(started)[0][-1])
    return stages


def run_metrics(
    times_s: FloatArray,
    poses: FloatArray,
    speeds_m_s: FloatArray,
    directions: FloatArray,
    formation: Formation,
    graph: SensingGraph,
    speed_m_s: float,
    fit_scale: bool,
    edge_distances_m: FloatArray | None = None,
    fit: FormationFit | None = None,
) -> tuple[RunMetrics, FormationFit]:
    """Metrics of a run: poses (T, n, 3), speeds (T, n) in m/s, directions (T, n, 2).

    ``edge_distances_m`` (m,) are the desired edge lengths of a fixed-scale run;
    otherwise the desired formation's own lengths times the fitted scale. ``fit``: the
    fit of every sample when it is not ``formation``'s alone (a shape sequence:
    :func:`fit_stages`); ``formation`` is then the one of the final sample.
    """
    if fit is None:
        fit = fit_formation(poses[..., :2], formation, fit_scale)
    relative = fit.relative_error
    final_scale = float(fit.scale[-1])
    desired = (
        formation.edge_lengths_m(graph) * final_scale
        if edge_distances_m is None
        else np.asarray(edge_distances_m)
    )
    lengths = neighbour_distances_m(poses[-1, :, :2], graph)
    heading = heading_error_rad(poses[-1, :, 2], directions[-1])
    metrics = RunMetrics(
        duration_s=float(times_s[-1] - times_s[0]),
        formation_size_m=float(fit.size_m[-1]),
        formation_error_m=float(fit.error_m[-1]),
        formation_error_fraction=float(relative[-1]),
        fitted_scale=final_scale,
        convergence_time_s=convergence_time_s(times_s, relative),
        max_heading_error_deg=float(np.rad2deg(np.max(np.abs(heading)))),
        max_speed_error_fraction=float(np.max(np.abs(speeds_m_s[-1] - speed_m_s)) / speed_m_s),
        max_edge_length_error_fraction=float(np.max(np.abs(lengths - desired) / desired)),
        mean_edge_length_m=float(np.mean(lengths)),
    )
    return metrics, fit


def mission_formations(mission: Mission) -> tuple[Formation, ...]:
    """The formation of each stage of the mission (one, without a shape_sequence)."""
    if mission.shape_sequence is None:
        return (mission.formation,)
    return tuple(stage.formation for stage in mission.shape_sequence.stages)


def mission_run_metrics(
    mission: Mission,
    times_s: FloatArray,
    poses: FloatArray,
    speeds_m_s: FloatArray,
    directions: FloatArray,
    stage_clock_s: FloatArray | None = None,
) -> tuple[RunMetrics, FormationFit]:
    """run_metrics for a run of ``mission``: the scale is fitted for the free-scale law only,
    and a fixed-scale run is judged against the mission's own edge distances. A mission
    with a shape_sequence is judged at each sample against the formation in force then
    (:func:`stages_in_force`), its stage times read on ``stage_clock_s`` (T,) (default
    ``times_s``: the agents' own clock).

    poses (T, n, 3) [east_m, north_m, yaw_rad]; speeds (T, n) m/s (commanded on the
    unicycle, measured in flight); directions (T, n, 2) unit p.
    """
    distances = (
        None if mission.scale_term is None else np.array(mission.scale_term.edge_distances_m)
    )
    formation = mission.formation
    fit = None
    if mission.shape_sequence is not None:
        clock = times_s if stage_clock_s is None else stage_clock_s
        stages = stages_in_force(mission, clock, directions, poses[..., :2])
        formations = mission_formations(mission)
        fit = fit_stages(poses[..., :2], formations, stages, mission.scale_term is None)
        formation = formations[int(stages[-1])]
    return run_metrics(
        times_s,
        poses,
        speeds_m_s,
        directions,
        formation,
        mission.graph,
        mission.law.speed_m_s,
        fit_scale=mission.scale_term is None,
        edge_distances_m=distances,
        fit=fit,
    )


@dataclass
class ConvergenceWatch:
    """Decides, sample by sample, when a live flight may stop: once the formation error has
    stayed below CONVERGENCE_FRACTION of its size for ``margin_s``.

    Fed true or logged positions in the mission's frame; used by ``formation run``'s
    monitor, by the SITL in lockstep and by the in-memory network, so that all three stop
    on the same rule.
    """

    mission: Mission
    margin_s: float
    """Time to keep flying after convergence, s."""
    converged_since_s: float | None = None
    """Time since which the error has stayed below the threshold, s (None: it is above)."""
    error_fraction: float = float("nan")
    """The latest formation error as a fraction of the fitted size."""

    def update(self, time_s: float, positions_m: ArrayLike) -> bool:
        """One sample of (n, 2) positions at ``time_s``; True once the flight may stop."""
        fit = fit_formation(
            np.asarray(positions_m, dtype=float),
            self.mission.formation,
            self.mission.scale_term is None,
        )
        self.error_fraction = float(fit.relative_error[0])
        if self.error_fraction < CONVERGENCE_FRACTION:
            if self.converged_since_s is None:
                self.converged_since_s = time_s
        else:
            self.converged_since_s = None
        since = self.converged_since_s
        return since is not None and time_s - since >= self.margin_s - 1e-9

"""Oriented formations against the paper's free-rotation law, on the unicycle and on JSBSim.

For each mission, flies the law with its ``guidance.orientation`` term (oriented) and the
same mission without it (free rotation, the baseline) in the same run, on the Dubins
unicycle (as ``formation sim``) and closed-loop on JSBSim (as ``formation compare``), and
prints:

- the straight-line table: formation error (similarity fit, % of the size) and
  orientation error (rotation of the best-fit formation relative to R(p) q*, deg)
  at a few times, the convergence time to 1 % and the fitted scale;
- for a route, one row per corner: the largest formation and orientation errors between
  the corner and the next, how long after the corner the error is back below 1 % for
  good (within that span), the share of samples with some aircraft's command at a
  Dubins limit (v_min, v_max or omega_max), and the range of the commands; a route with
  a twin in FILLETED (``guidance.corner: fillet``) is flown with both corners, step and
  fillet;

and writes a figure of the route run (error and orientation against time, the corners
marked) into ``--out``.

    python benchmarks/study_oriented.py                       # unicycle and JSBSim
    python benchmarks/study_oriented.py --no-jsbsim           # unicycle only
    python benchmarks/study_oriented.py --out runs/oriented   # where the figure goes
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path

import numpy as np

from guidance.gain_cache import designed_gains
from guidance.kinematic_run import run_kinematic
from guidance.metrics import CONVERGENCE_FRACTION, convergence_time_s, orientation_error_rad
from guidance.mission import Mission, load_mission

REPO = Path(__file__).resolve().parents[1]
MISSIONS = (
    REPO / "missions" / "j3cub-triangle-oriented.yaml",
    REPO / "missions" / "j3cub-triangle-oriented-route.yaml",
)
FILLETED = {
    "j3cub-triangle-oriented-route": REPO / "missions" / "j3cub-triangle-oriented-route-fillet.yaml"
}
"""Each route mission's twin with ``guidance.corner: fillet``, flown next to it."""
SHAPES = REPO / "missions" / "j3cub-triangle-shapes.yaml"
SAMPLE_TIMES_S = (30.0, 60.0, 120.0)


@dataclasses.dataclass(frozen=True)
class Flight:
    """What the tables need from one flight, whichever simulator flew it."""

    times_s: np.ndarray
    """(T,) s."""
    relative_error: np.ndarray
    """(T,) formation error / size."""
    orientation_deg: np.ndarray
    """(T,) orientation error, deg."""
    scale: np.ndarray
    """(T,) fitted scale."""
    commands: np.ndarray
    """(T, n, 2) [v_m_s, omega_rad_s] issued."""
    directions: np.ndarray
    """(T, n, 2) unit p."""


def free_rotation(mission: Mission) -> Mission:
    """The same mission without the orientation term (the paper's law)."""
    return dataclasses.replace(mission, law=dataclasses.replace(mission.law, orientation=None))


def fly_unicycle(mission: Mission, cache: Path) -> Flight:
    run = run_kinematic(mission, designed_gains(mission, cache))
    r = run.result
    return _flight(mission, r.times_s, r.poses, r.commands, r.directions)


def fly_jsbsim(mission: Mission, cache: Path) -> Flight:
    from closed_loop.runner import fly_mission  # JSBSim only when asked for

    run = fly_mission(mission, designed_gains(mission, cache), rng=np.random.default_rng(0))
    h = run.history
    return _flight(mission, h.times_s, h.poses, h.commanded, h.directions)


def _flight(
    mission: Mission,
    times_s: np.ndarray,
    poses: np.ndarray,
    commands: np.ndarray,
    directions: np.ndarray,
) -> Flight:
    from guidance.metrics import fit_formation

    fit = fit_formation(poses[..., :2], mission.formation, mission.scale_term is None)
    orient = np.rad2deg(orientation_error_rad(poses[..., :2], mission.formation, directions))
    return Flight(times_s, fit.relative_error, orient, fit.scale, commands, directions)


def at(flight: Flight, time_s: float) -> int:
    return int(np.argmin(np.abs(flight.times_s - time_s)))


def straight_row(label: str, flight: Flight) -> str:
    cells = []
    for t in (*SAMPLE_TIMES_S, float(flight.times_s[-1])):
        k = at(flight, t)
        cells.append(f"{100 * flight.relative_error[k]:6.2f} % {flight.orientation_deg[k]:7.1f}")
    conv = convergence_time_s(flight.times_s, flight.relative_error)
    conv_text = "never" if conv is None else f"{conv:5.1f}"
    return f"| {label:<22} | " + " | ".join(cells) + f" | {conv_text} | {flight.scale[-1]:.3f} |"


def corner_spans_s(mission: Mission, flight: Flight) -> list[tuple[float, float]]:
    """(start, end) of each corner of the route, s: from when the first aircraft's p
    leaves the leg before (a step: it takes the new leg; a fillet: its p starts turning)
    until the last aircraft's p is the new leg's."""
    legs = mission.plan.leg_directions()  # (L, 2)
    along = np.einsum("tnc,lc->tnl", flight.directions, legs)  # (T, n, L)
    spans = []
    after = 0
    for c in range(1, len(legs)):
        left = np.nonzero(np.any(along[after:, :, c - 1] < 1.0 - 1e-12, axis=1))[0]
        if not left.size:
            break
        start = after + int(left[0])
        arrived = np.nonzero(np.all(along[start:, :, c] > 1.0 - 1e-12, axis=1))[0]
        end = start + int(arrived[0]) if arrived.size else len(flight.times_s) - 1
        spans.append((float(flight.times_s[start]), float(flight.times_s[end])))
        after = end
    return spans


def corner_times_s(mission: Mission, flight: Flight) -> list[float]:
    """When the first aircraft's p leaves each leg of the mission's route, s."""
    return [start for start, _ in corner_spans_s(mission, flight)]


def at_limits(mission: Mission, commands: np.ndarray) -> np.ndarray:
    """(T,) True where some aircraft's command sits at a Dubins limit."""
    lim = mission.law.limits
    v, omega = commands[..., 0], commands[..., 1]
    hit = (
        (v <= lim.v_min_m_s + 1e-6)
        | (v >= lim.v_max_m_s - 1e-6)
        | (np.abs(omega) >= lim.omega_max_rad_s - 1e-9)
    )
    return np.asarray(np.any(hit, axis=1))


CORNER_HEADER = (
    "| law, simulator | corner (first aircraft) | p turning until | max formation error "
    "| max abs orientation error, deg | back within 1 % after | samples at a limit "
    "| commanded v, m/s (min - max) | max abs omega, rad/s "
    "| orientation error at span end, deg |\n|---|---|---|---|---|---|---|---|---|---|"
)


def corner_rows(label: str, mission: Mission, flight: Flight) -> list[str]:
    """One row per corner; the span runs from the corner's start to the next one's (or the
    end of the flight)."""
    corners = corner_spans_s(mission, flight)
    rows = []
    limits = at_limits(mission, flight.commands)
    for c, (start, turned) in enumerate(corners):
        end = corners[c + 1][0] if c + 1 < len(corners) else float(flight.times_s[-1])
        span = (flight.times_s >= start) & (flight.times_s < end)
        times = flight.times_s[span]
        back = convergence_time_s(times, flight.relative_error[span], CONVERGENCE_FRACTION)
        back_text = "not within span" if back is None else f"{back - start:5.1f} s"
        v = flight.commands[span][..., 0]
        omega = flight.commands[span][..., 1]
        rows.append(
            f"| {label:<22} | {c + 1} at {start:5.1f} s | {turned:5.1f} s "
            f"| {100 * np.max(flight.relative_error[span]):6.1f} % "
            f"| {np.max(np.abs(flight.orientation_deg[span])):6.1f} "
            f"| {back_text} | {100 * np.mean(limits[span]):5.1f} % "
            f"| {np.nanmin(v):4.1f} - {np.nanmax(v):4.1f} | {np.nanmax(np.abs(omega)):.3f} "
            f"| {flight.orientation_deg[span][-1]:6.1f} |"
        )
    return rows


def route_figure(path: Path, mission: Mission, flights: dict[str, Flight]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_o) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, flight in flights.items():
        ax_e.semilogy(flight.times_s, np.maximum(flight.relative_error, 1e-6), label=label)
        ax_o.plot(flight.times_s, flight.orientation_deg, label=label)
        for t in corner_times_s(mission, flight):
            ax_e.axvline(t, color="0.7", lw=0.8)
            ax_o.axvline(t, color="0.7", lw=0.8)
    ax_e.axhline(CONVERGENCE_FRACTION, color="k", ls=":", lw=0.8)
    ax_e.set_ylabel("formation error / size")
    ax_o.set_ylabel("orientation error, deg")
    ax_o.set_xlabel("time, s")
    ax_e.legend(fontsize=8)
    ax_e.set_title(f"{mission.name}: corners in grey")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


@dataclasses.dataclass(frozen=True)
class ShapeFlight:
    """A flight of a shape sequence: times on the agents' clock, poses, commands, p."""

    times_s: np.ndarray
    """(T,) s."""
    poses: np.ndarray
    """(T, n, 3) ENU poses."""
    commands: np.ndarray
    """(T, n, 2) [v_m_s, omega_rad_s] (NaN where none was in force)."""
    directions: np.ndarray
    """(T, n, 2) unit p."""


def shapes_unicycle(mission: Mission, cache: Path) -> tuple[ShapeFlight, np.ndarray]:
    from guidance.gain_cache import stage_designs
    from guidance.mission import sequence_law
    from guidance.shape_flight import simulate_sequence

    law = sequence_law(mission, stage_designs(mission, cache))
    run = simulate_sequence(law, mission.plan, mission.initial.poses, mission.duration_s, 0.1)
    r = run.result
    return ShapeFlight(r.times_s, r.poses, r.commands, r.directions), run.started_s


def shapes_mavlink(mission_path: Path, cache: Path, out: Path, duration_s: float) -> ShapeFlight:
    """`formation run --network memory --profile ardupilot` (JSBSim), read from its tlogs."""
    from formation_cli.flight_evaluation import evaluate_flight, find_flight_logs
    from formation_cli.main import main as formation_main
    from mavlink_bridge.logs.flight_log import decode_flight_log

    runs = out / "runs"
    argv = ["--log-level", "WARNING", "run", str(mission_path), "--network", "memory"]
    argv += ["--profile", "ardupilot", "--duration-s", str(duration_s)]
    formation_main([*argv, "--runs-dir", str(runs), "--cache-dir", str(cache)])
    run_dir = sorted(runs.iterdir())[-1]
    tlogs, run_mission = find_flight_logs([run_dir])
    assert run_mission is not None
    s = evaluate_flight(decode_flight_log(tlogs), load_mission(run_mission)).series
    commands = np.stack([s.commanded_airspeed_m_s, s.commanded_turn_rate_enu_rad_s], axis=-1)
    return ShapeFlight(s.autopilot_time_s, s.poses, commands, s.directions)


def shape_rows(label: str, mission: Mission, flight: ShapeFlight) -> list[str]:
    from guidance.metrics import fit_formation

    sequence = mission.shape_sequence
    assert sequence is not None
    t = flight.times_s
    lim = mission.law.limits
    rows = []
    starts = []
    for stage in sequence.stages[1:]:
        if stage.start_time_s is not None:
            starts.append(stage.start_time_s)
        else:
            # The first aircraft on the leg from the stage's waypoint.
            legs = mission.plan.leg_directions()
            leg = np.argmax(np.einsum("tnc,lc->tnl", flight.directions, legs), axis=-1)
            starts.append(float(t[np.nonzero(leg.max(axis=1) >= stage.start_waypoint)[0][0]]))
    for s, start in enumerate(starts, start=1):
        stage = sequence.stages[s]
        end = starts[s] if s < len(starts) else float(t[-1])
        span = (t >= start) & (t <= end)
        fit = fit_formation(flight.poses[span, :, :2], stage.formation, False)
        orient = np.rad2deg(
            orientation_error_rad(
                flight.poses[span, :, :2], stage.formation, flight.directions[span]
            )
        )
        reached = convergence_time_s(t[span], fit.relative_error)
        during = t[span] <= (reached if reached is not None else end)
        before = fit_formation(flight.poses[span, :, :2], sequence.stages[s - 1].formation, False)
        worst = np.minimum(fit.relative_error, before.relative_error)[during]
        c = flight.commands[span]
        with np.errstate(invalid="ignore"):
            step_v = np.nanmax(np.abs(np.diff(c[..., 0], axis=0))[during[:-1]])
            step_w = np.nanmax(np.abs(np.diff(c[..., 1], axis=0))[during[:-1]])
        hit = np.mean(
            at_limits(mission, np.nan_to_num(c, nan=0.5 * (lim.v_min_m_s + lim.v_max_m_s)))[during]
        )
        rows.append(
            f"| {label:<18} | {s}: {stage.name} at {start:5.1f} s "
            f"| {'not reached' if reached is None else f'{reached - start:5.1f} s'} "
            f"| {100 * np.max(fit.relative_error[during]):5.1f} % "
            f"| {100 * np.max(worst):5.1f} % "
            f"| {np.max(np.abs(orient[during])):6.1f} "
            f"| {step_v:.3f} / {step_w:.4f} | {100 * hit:4.1f} % "
            f"| {100 * fit.relative_error[-1]:.2f} %, {orient[-1]:.1f} |"
        )
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--no-jsbsim", action="store_true", help="unicycle only")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "study-oriented")
    parser.add_argument("--cache", type=Path, default=REPO / ".formation-cache" / "gains")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    simulators = [("unicycle", fly_unicycle)]
    if not args.no_jsbsim:
        simulators.append(("JSBSim", fly_jsbsim))
    for path in MISSIONS:
        oriented = load_mission(path)
        route = oriented.plan.waypoints_m is not None
        header = " | ".join(f"t = {t:.0f} s" for t in SAMPLE_TIMES_S)
        print(f"\n{oriented.name} (cells: formation error, orientation error in deg)")
        print(f"| law, simulator | {header} | end | converged (1 %), s | scale |")
        print("|---|" + "---|" * (len(SAMPLE_TIMES_S) + 3))
        flights: dict[str, Flight] = {}
        laws = [("free", free_rotation(oriented)), ("oriented", oriented)]
        if oriented.name in FILLETED:
            laws[1] = ("oriented, step", oriented)
            laws.append(("oriented, fillet", load_mission(FILLETED[oriented.name])))
        for sim_name, fly in simulators:
            for law_name, mission in laws:
                label = f"{law_name}, {sim_name}"
                flights[label] = fly(mission, args.cache)
                print(straight_row(label, flights[label]), flush=True)
        if route:
            print(f"\n{oriented.name}: through each corner (until the next corner or the end)")
            print(CORNER_HEADER)
            for label, flight in flights.items():
                for row in corner_rows(label, oriented, flight):
                    print(row)
            figure = args.out / f"{oriented.name}.png"
            route_figure(figure, oriented, flights)
            print(f"\nfigure: {figure}")
    shapes = load_mission(SHAPES)
    print(
        f"\n{shapes.name}: each change (transition_s = "
        f"{shapes.shape_sequence.transition_s if shapes.shape_sequence else 0:g} s)"
    )
    print(
        "| simulator | stage, start (first aircraft) | transition time (to 1 %) "
        "| max error to the new stage | max error to the nearer of old and new "
        "| max abs orientation error, deg | max command step per sample (m/s / rad/s) "
        "| samples at a limit | error, orientation at span end |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    unicycle, _ = shapes_unicycle(shapes, args.cache)
    for row in shape_rows("unicycle", shapes, unicycle):
        print(row)
    if not args.no_jsbsim:
        flight = shapes_mavlink(SHAPES, args.cache, args.out, 330.0)
        for row in shape_rows("JSBSim, MAVLink", shapes, flight):
            print(row)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

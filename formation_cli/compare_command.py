"""``formation compare``: the law flown on the Dubins unicycle and on JSBSim, side by side."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

import numpy as np

from closed_loop.compare import (
    ALTITUDE_BAND_M,
    FORMATION_BAND,
    HEADING_BAND_DEG,
    Comparison,
    compare_mission,
)
from closed_loop.mission_fleet import aircraft_config, mission_with_wind
from closed_loop.runner import TRACK_ANGLES, ClosedLoopConfig, ClosedLoopError
from fdm import FdmError
from formation_cli.compare_figures import (
    in_moving_frame,
    plot_altitude_and_bank,
    plot_command_tracking,
    plot_formation_error,
    plot_trajectory_overlay,
)
from formation_cli.figures import (
    plot_snapshots,
    plot_time_series,
    plot_trajectories,
    snapshot_instants_s,
)
from formation_cli.kinematic_commands import add_common_arguments
from formation_cli.run_directory import new_run_directory, write_metrics
from guidance.gain_cache import designed_gains
from guidance.mission import Mission, load_mission

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``compare`` subcommand to ``formation``'s subparsers."""
    parser = subparsers.add_parser(
        "compare",
        help="fly the mission on the Dubins unicycle and on JSBSim aircraft; compare them",
        description="Fly the mission's saturated law ((21) with (2) or (9)) twice from the same "
        "initial poses: on the Dubins unicycle and closed-loop on JSBSim aircraft with the "
        "low-level autopilot, the guidance evaluated at its own rate from the aircraft's true "
        "states. Print a table of both, and write runs/<mission>-compare-<time>/ with "
        "metrics.json, histories.npz and figures. Exits 1 unless the flight meets the "
        f"acceptance criteria (formation error below {100 * FORMATION_BAND:g} % of its size "
        f"to the end, altitude within {ALTITUDE_BAND_M:g} m throughout, track within "
        f"{HEADING_BAND_DEG:g} deg of p at the end).",
    )
    add_common_arguments(parser)
    parser.add_argument(
        "--guidance-rate-hz",
        type=float,
        default=10.0,
        help="rate of the guidance law on the aircraft, Hz; divides 120 (default: %(default)s)",
    )
    parser.add_argument(
        "--track-angle",
        choices=TRACK_ANGLES,
        default="course",
        help="the aircraft angle the law reads as theta: ground course (p flown over ground) "
        "or nose heading (formation in the air mass) (default: %(default)s)",
    )
    parser.add_argument(
        "--wind-north-m-s", type=float, default=None, help="steady wind towards north, m/s"
    )
    parser.add_argument(
        "--wind-east-m-s", type=float, default=None, help="steady wind towards east, m/s"
    )
    parser.add_argument(
        "--turbulence-severity",
        type=int,
        default=None,
        help="milspec (Dryden) turbulence severity 0..7 (0: none); overrides the mission",
    )
    parser.add_argument(
        "--turbulence-windspeed-20ft-m-s",
        type=float,
        default=None,
        help="wind at 20 ft that scales low-altitude turbulence, m/s (default: the mission's, "
        "else 7.7)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the aircraft's turbulence (default: 0)"
    )
    parser.add_argument(
        "--runs-dir", type=Path, default=Path("runs"), help="where run directories go"
    )
    parser.set_defaults(handler=compare_command)


def _overridden(args: argparse.Namespace) -> bool:
    return any(
        getattr(args, name) is not None
        for name in (
            "wind_north_m_s",
            "wind_east_m_s",
            "turbulence_severity",
            "turbulence_windspeed_20ft_m_s",
        )
    )


def _wind_dict(mission: Mission) -> dict[str, Any] | None:
    wind = mission.wind
    if wind is None:
        return None
    turbulence = wind.turbulence
    windspeed = 0.0 if turbulence is None else turbulence.windspeed_20ft_m_s
    return {
        "north_m_s": wind.north_m_s,
        "east_m_s": wind.east_m_s,
        "down_m_s": wind.down_m_s,
        "turbulence_severity": 0 if turbulence is None else turbulence.severity,
        "turbulence_windspeed_20ft_m_s": windspeed,
    }


def compare_command(args: argparse.Namespace) -> int:
    """Fly both, print the table, write runs/<mission>-compare-<time>/."""
    mission = load_mission(args.mission)
    aircraft_config(mission)  # a kinematic-only mission fails here, before any flying
    if _overridden(args):
        mission = mission_with_wind(
            mission,
            north_m_s=args.wind_north_m_s,
            east_m_s=args.wind_east_m_s,
            turbulence_severity=args.turbulence_severity,
            turbulence_windspeed_20ft_m_s=args.turbulence_windspeed_20ft_m_s,
        )
    try:
        config = ClosedLoopConfig(
            guidance_rate_hz=args.guidance_rate_hz, track_angle=args.track_angle
        )
    except ValueError as err:
        logger.error("%s", err)
        return 2
    design = designed_gains(mission, args.cache_dir)
    next_report = [0.0]

    def kinematic_progress(t_s: float) -> None:
        if t_s >= next_report[0]:
            logger.info("unicycle: simulated %.0f / %.0f s", t_s, mission.duration_s)
            next_report[0] += mission.duration_s / 10.0

    try:
        comparison = compare_mission(
            mission,
            design,
            config,
            rng=np.random.default_rng(args.seed),
            kinematic_progress=kinematic_progress,
        )
    except ClosedLoopError as err:  # the flight diverged: a failed flight
        logger.error("%s", err)
        return 1
    except FdmError as err:  # the aircraft could not be built or trimmed: a setup error
        logger.error("%s", err)
        return 2
    out = new_run_directory(args.runs_dir, f"{mission.name}-compare")
    write_metrics(out, _metrics(comparison, args, design.gamma))
    _write_histories(out, comparison)
    _write_figures(out, comparison)
    _print_table(comparison)
    print(f"results                    {out}")
    return 0 if comparison.acceptance.all_met else 1


def _metrics(c: Comparison, args: argparse.Namespace, gamma: float) -> dict[str, Any]:
    m = c.mission
    return {
        "mission": m.name,
        "mission_hash": m.content_hash,
        "gamma_per_s": gamma,
        "guidance_rate_hz": c.flight.config.guidance_rate_hz,
        "track_angle": c.flight.config.track_angle,
        "wind": _wind_dict(m),
        "wind_overridden": _overridden(args),
        "turbulence_seed": args.seed,
        "acceptance_bands": {
            "formation_fraction": FORMATION_BAND,
            "altitude_m": ALTITUDE_BAND_M,
            "heading_deg": HEADING_BAND_DEG,
        },
        "unicycle": {
            **c.unicycle.metrics.as_dict(),
            "convergence_time_band_s": c.unicycle_convergence_time_band_s,
        },
        "jsbsim": {
            **c.flight.metrics.as_dict(),
            **c.flight_summary.as_dict(),
            "altitude_band_by_agent_m": [
                [float(e.min()), float(e.max())] for e in c.flight.history.altitude_error_m.T
            ],
        },
        "acceptance": {**c.acceptance.as_dict(), "all_met": c.acceptance.all_met},
    }


def _write_histories(out: Path, c: Comparison) -> None:
    r, h = c.unicycle.result, c.flight.history
    np.savez_compressed(
        out / "histories.npz",
        unicycle_times_s=r.times_s,
        unicycle_poses=r.poses,
        unicycle_commands=r.commands,
        unicycle_directions=r.directions,
        unicycle_relative_error=c.unicycle.fit.relative_error,
        jsbsim_times_s=h.times_s,
        jsbsim_poses=h.poses,
        jsbsim_position_enu_m=h.position_enu_m,
        jsbsim_heading_yaw_rad=h.heading_yaw_rad,
        jsbsim_course_yaw_rad=h.course_yaw_rad,
        jsbsim_directions=h.directions,
        jsbsim_commanded=h.commanded,
        jsbsim_achieved=h.achieved,
        jsbsim_altitude_error_m=h.altitude_error_m,
        jsbsim_bank_rad=h.bank_rad,
        jsbsim_wind_ned_m_s=h.wind_ned_m_s,
        jsbsim_relative_error=c.flight.fit.relative_error,
    )


def _write_figures(out: Path, c: Comparison) -> None:
    m = c.mission
    r, h = c.unicycle.result, c.flight.history
    title = f"{m.name}: {m.description}"
    graph = m.graph
    plot_trajectories(out / "trajectories_unicycle.png", r.times_s, r.poses, graph, title)
    plot_trajectories(out / "trajectories_jsbsim.png", h.times_s, h.poses, graph, title)
    c_m_s = m.law.speed_m_s
    plot_trajectory_overlay(
        out / "trajectories_overlay.png",
        in_moving_frame(r.times_s, r.poses, r.directions, c_m_s),
        in_moving_frame(h.times_s, h.poses, h.directions, c_m_s),
        graph,
        title,
        frame_label=f"east (m), relative to a point moving at c = {c_m_s:g} m/s along p",
    )
    instants = snapshot_instants_s(m.duration_s, c.flight.metrics.convergence_time_s)
    plot_snapshots(out / "snapshots_jsbsim.png", h.times_s, h.poses, graph, title, instants)
    plot_formation_error(
        out / "formation_error.png",
        {
            "unicycle": (r.times_s, c.unicycle.fit.relative_error),
            "JSBSim": (h.times_s, c.flight.fit.relative_error),
        },
        title,
    )
    plot_command_tracking(
        out / "commands.png", r.times_s, r.commands, h.times_s, h.commanded, h.achieved, title
    )
    plot_time_series(
        out / "time_series_jsbsim.png",
        h.times_s,
        c.flight.fit.relative_error,
        h.commanded,
        title,
        achieved=h.achieved,
    )
    plot_altitude_and_bank(
        out / "altitude_bank.png", h.times_s, h.altitude_error_m, h.bank_rad, title, ALTITUDE_BAND_M
    )


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f} s"


def _print_table(c: Comparison) -> None:
    m, u, f, s = c.mission, c.unicycle.metrics, c.flight.metrics, c.flight_summary
    wind = _wind_dict(m)
    if wind is None:
        air = "calm"
    else:
        air = f"wind N {wind['north_m_s']:g} E {wind['east_m_s']:g} m/s"
        if wind["turbulence_severity"]:
            air += (
                f", turbulence severity {wind['turbulence_severity']}"
                f" ({wind['turbulence_windspeed_20ft_m_s']:g} m/s at 20 ft)"
            )
    band = f"{100 * FORMATION_BAND:g} %"
    track = f"{f.max_heading_error_deg:.3g} deg"
    nose = f"{s.final_max_nose_heading_error_deg:.3g} deg"
    speed_u = f"{100 * u.max_speed_error_fraction:.2g} % of c"
    speed_f = f"{100 * f.max_speed_error_fraction:.2g} % of c"
    last_fifth = (
        f"mean {100 * s.mean_relative_error_last_fifth:.2g} %, "
        f"max {100 * s.max_relative_error_last_fifth:.2g} %"
    )
    altitude = f"{s.max_altitude_error_m:.2f} m (RMS {s.rms_altitude_error_m:.2f} m)"
    rows = [
        ("converged (<1 % size)", _seconds(u.convergence_time_s), _seconds(f.convergence_time_s)),
        (
            f"converged (<{band} size)",
            _seconds(c.unicycle_convergence_time_band_s),
            _seconds(s.convergence_time_band_s),
        ),
        (
            "final formation error",
            f"{u.formation_error_m:.3g} m ({100 * u.formation_error_fraction:.2g} %)",
            f"{f.formation_error_m:.3g} m ({100 * f.formation_error_fraction:.2g} %)",
        ),
        ("formation size (RMS)", f"{u.formation_size_m:.1f} m", f"{f.formation_size_m:.1f} m"),
        ("fitted scale", f"{u.fitted_scale:.3f}", f"{f.fitted_scale:.3f}"),
        ("mean edge length", f"{u.mean_edge_length_m:.1f} m", f"{f.mean_edge_length_m:.1f} m"),
        ("max track error at end", f"{u.max_heading_error_deg:.3g} deg", track),
        ("max nose-heading error at end", "-", nose),
        ("max speed error at end", speed_u, speed_f),
        ("error/size, last fifth", "-", last_fifth),
        ("max |altitude error|", "-", altitude),
        ("max |bank|", "-", f"{s.max_bank_deg:.1f} deg"),
        ("airspeed - command (RMS)", "0", f"{s.rms_airspeed_error_m_s:.2f} m/s"),
        ("turn rate - command (RMS)", "0", f"{s.rms_turn_rate_error_rad_s:.4f} rad/s"),
    ]
    a = c.acceptance
    print(f"mission                    {m.name} ({m.agent_count} agents), {air}")
    print(
        f"guidance                   {c.flight.config.guidance_rate_hz:g} Hz on JSBSim, "
        f"theta = {c.flight.config.track_angle}"
    )
    print(f"{'':27}{'unicycle':>24}  {'JSBSim':>28}")
    for name, left, right in rows:
        print(f"{name:27}{left:>24}  {right:>28}")
    print(
        f"acceptance (JSBSim)        formation {'ok' if a.formation_converged else 'FAILED'}, "
        f"altitude {'ok' if a.altitude_held else 'FAILED'}, "
        f"heading {'ok' if a.heading_aligned else 'FAILED'}"
    )

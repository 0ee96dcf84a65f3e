"""``formation design`` and ``formation sim``: the kinematic half of the project."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from formation_cli.figures import (
    plot_snapshots,
    plot_time_series,
    plot_trajectories,
    snapshot_instants_s,
)
from formation_cli.run_directory import new_run_directory, write_metrics
from guidance.gain_cache import designed_gains
from guidance.gain_design import AUTO_EXACT_MAX_AGENTS
from guidance.gain_file import gains_path, save_design
from guidance.gain_record import METHOD_CHOICES
from guidance.kinematic_run import run_kinematic
from guidance.mission import load_mission

logger = logging.getLogger(__name__)


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments shared by the commands that need designed gains."""
    parser.add_argument("mission", type=Path, help="mission YAML file (see missions/)")
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=Path(".formation-cache/gains"),
        help="where designed gains are kept, keyed by the mission's design hash "
        "(default: %(default)s)",
    )


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``design`` and ``sim`` to the ``formation`` command."""
    design = subparsers.add_parser(
        "design",
        help="design the mission's gains (SDP of Algorithm 1); print gamma and the spectrum",
        description="Solve the SDP (12)-(13) for the mission's formation and sensing graph, "
        "verify the result (Theorem 1's conditions), print gamma, the spectrum, the solver and "
        "its time, and write the gains to the cache keyed by the mission's design hash. "
        "--export FILE also writes them where a companion computer can take them: "
        "`formation guide --gains FILE` flies them without the SDP solver installed.",
    )
    add_common_arguments(design)
    design.add_argument("--redesign", action="store_true", help="ignore cached gains")
    design.add_argument(
        "--method",
        choices=METHOD_CHOICES,
        default="auto",
        help="exact: the SDP through cvxpy; fast: the structured barrier method; auto: exact "
        f"up to {AUTO_EXACT_MAX_AGENTS} agents, fast above (default: %(default)s)",
    )
    design.add_argument(
        "--export",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the verified gains, with the mission's design hash, to FILE",
    )
    design.set_defaults(handler=design_command)

    sim = subparsers.add_parser(
        "sim",
        help="fly the mission on Dubins unicycles and write metrics and figures",
        description="Simulate the mission's law ((21) with (2) or (9)) on the Dubins unicycle "
        "(14)-(15), print the metrics and write runs/<mission>-<time>/ with metrics.json and "
        "figures like the paper's Figs. 4-7. Exits 1 if the formation did not converge.",
    )
    add_common_arguments(sim)
    sim.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where run directories go")
    sim.set_defaults(handler=sim_command)


def design_command(args: argparse.Namespace) -> int:
    """Design (or re-design with --redesign) the mission's gains and print the result."""
    mission = load_mission(args.mission)
    design = designed_gains(mission, args.cache_dir, redesign=args.redesign, method=args.method)
    if args.export is not None:
        save_design(mission, design, args.export)
    print(
        f"mission      {mission.name} "
        f"({mission.agent_count} agents, {len(mission.graph.edges)} edges)"
    )
    picked = (
        f" (auto: exact up to {AUTO_EXACT_MAX_AGENTS} agents, fast above)"
        if args.method == "auto"
        else ""
    )
    print(f"method       {design.method}{picked}")
    print(f"form         {design.form}, ||A||_2 <= {design.norm_bound:g}")
    print(f"solver       {design.solver} ({design.status}), {design.solve_time_s * 1e3:.1f} ms")
    print(f"gamma        {design.gamma:.6f} 1/s")
    spectrum = " ".join(f"{x:.4f}" for x in design.eigenvalues)
    print(f"spectrum     {spectrum}")
    for reduced in design.reduced:
        label = f"without {reduced.removed}"
        if reduced.design is None:
            print(f"{label:<12} BREAKS: {reduced.breaks}")
            logger.warning("%s: member loss: %s", mission.name, reduced.breaks)
        else:
            print(f"{label:<12} gamma {reduced.design.gamma:.6f} 1/s (verified)")
    print(f"design hash  {mission.design_hash()}")
    print(f"gains        {gains_path(mission, args.cache_dir)}")
    if args.export is not None:
        print(f"exported     {args.export}")
    return 0


def sim_command(args: argparse.Namespace) -> int:
    """Fly the mission on Dubins unicycles, print the metrics and write runs/<mission>-<time>/."""
    mission = load_mission(args.mission)
    design = designed_gains(mission, args.cache_dir)
    next_report = [0.0]

    def progress(t_s: float) -> None:
        if t_s >= next_report[0]:
            logger.info("simulated %.0f / %.0f s", t_s, mission.duration_s)
            next_report[0] += mission.duration_s / 10.0

    run = run_kinematic(mission, design, progress=progress)
    out = new_run_directory(args.runs_dir, mission.name)
    metrics = {
        "mission": mission.name,
        "mission_hash": mission.content_hash,
        "gamma_per_s": design.gamma,
        "integrator": mission.integrator,
        **run.metrics.as_dict(),
    }
    write_metrics(out, metrics)
    title = f"{mission.name}: {mission.description}"
    r = run.result
    plot_trajectories(out / "trajectories.png", r.times_s, r.poses, mission.graph, title)
    instants = snapshot_instants_s(mission.duration_s, run.metrics.convergence_time_s)
    plot_snapshots(out / "snapshots.png", r.times_s, r.poses, mission.graph, title, instants)
    plot_time_series(out / "time_series.png", r.times_s, run.fit.relative_error, r.commands, title)
    m = run.metrics
    converged = "never" if m.convergence_time_s is None else f"{m.convergence_time_s:.2f} s"
    print(f"mission                {mission.name} ({mission.agent_count} agents)")
    print(f"gamma                  {design.gamma:.4f} 1/s")
    print(f"converged (<1 % size)  {converged}")
    print(
        f"formation error        {m.formation_error_m:.3g} m "
        f"({100 * m.formation_error_fraction:.3g} % of {m.formation_size_m:.2f} m)"
    )
    print(f"fitted scale           {m.fitted_scale:.4f}")
    print(f"mean edge length       {m.mean_edge_length_m:.3f} m")
    print(f"max edge-length error  {100 * m.max_edge_length_error_fraction:.3g} %")
    print(f"max heading error      {m.max_heading_error_deg:.3g} deg")
    print(f"max speed error        {100 * m.max_speed_error_fraction:.3g} % of c")
    print(f"results                {out}")
    return 0 if m.convergence_time_s is not None else 1

"""``formation tune MISSION``: search the mission's gain_scale, turn_gain_rad_per_m (and the
scale term's gain_per_s) for the fastest convergence that settles, on the unicycle with the
airframe's lags or on JSBSim, and write a tuned copy of the mission (studies/tune.py)."""

from __future__ import annotations

import argparse
import csv
import logging
import math
from pathlib import Path

import yaml

from formation_cli.sweep_command import add_executor_arguments
from formation_cli.tune_figures import plot_search
from guidance.gain_cache import designed_gains
from guidance.mission import Mission, load_mission, refuse_shape_sequence
from guidance.simulator import ActuatorLag
from studies.engine import Progress, make_executor
from studies.errors import StudyError
from studies.tune import (
    AIRFRAME_LAGS,
    TUNE_MODELS,
    Evaluation,
    TuneError,
    Tuner,
    TuneSettings,
    best,
    minimum_budget_flights,
    mission_gains,
    search,
    tuned_mission_text,
    tuned_names,
)

logger = logging.getLogger(__name__)

DEFAULT_BUDGET_FLIGHTS = 600
DEFAULT_STARTS = 6


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``tune`` to the ``formation`` command."""
    tune = subparsers.add_parser(
        "tune",
        help="tune the mission's gain_scale, turn gain (and scale gain) for its aircraft",
        description="Fly the mission from K starts for each candidate gain_scale, "
        "turn_gain_rad_per_m (and scale_term gain_per_s for the fixed-scale law): a coarse "
        "log grid around the mission's values, then a compass search with step halving, on "
        "the unicycle with the airframe's measured speed and turn-rate lags or on JSBSim. The "
        "objective is the worst flight's convergence time (1 %% of the size), with a penalty "
        "for a flight that does not converge or does not settle (final error not below "
        "0.1 %%, or the turn rate saturating in formation). Prints the before/after table and "
        "writes the tuned mission (only those keys changed), the search table and a figure.",
    )
    tune.add_argument("mission", type=Path, help="mission YAML file")
    tune.add_argument(
        "--model",
        choices=TUNE_MODELS,
        default="unicycle-lag",
        help="what flies the candidates (default: %(default)s)",
    )
    tune.add_argument(
        "--budget",
        type=int,
        default=DEFAULT_BUDGET_FLIGHTS,
        metavar="FLIGHTS",
        help="most flights the search flies: K starts x the lags flown per candidate "
        "(default: %(default)s)",
    )
    tune.add_argument(
        "--starts",
        type=int,
        default=DEFAULT_STARTS,
        metavar="K",
        help="flights per candidate: the mission's start and K - 1 seeded random ones in the "
        "box of its starts (default: %(default)s)",
    )
    tune.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    add_executor_arguments(tune)
    tune.add_argument(
        "--out",
        type=Path,
        default=None,
        help="the tuned mission file (default: runs/tune-<name>/<name>-tuned.yaml); the "
        "search's table and figure are written beside it",
    )
    tune.add_argument(
        "--lag-speed-s",
        type=float,
        default=None,
        help="unicycle-lag: the airspeed loop's time constant, s (default: the aircraft's)",
    )
    tune.add_argument(
        "--lag-turn-rate-s",
        type=float,
        default=None,
        help="unicycle-lag: the turn-rate loop's time constant, s (default: the aircraft's)",
    )
    tune.add_argument(
        "--lag-max-acceleration-m-s2",
        type=float,
        default=None,
        help="unicycle-lag: the airspeed ramp limit, m/s^2 (default: the aircraft's)",
    )
    tune.add_argument(
        "--cache-dir",
        type=Path,
        default=Path(".formation-cache/gains"),
        help="where designed gains are kept (default: %(default)s)",
    )
    tune.set_defaults(handler=tune_command)


def check_arguments(args: argparse.Namespace, mission: Mission) -> TuneSettings:
    """The settings, or TuneError naming the flag (or the mission's key) that is wrong."""
    source = str(args.mission)
    if args.starts < 1:
        raise TuneError(f"--starts: must be >= 1, got {args.starts}")
    if args.workers is not None and args.workers < 0:
        raise TuneError(f"--workers: must be >= 0, got {args.workers}")
    refuse_shape_sequence(mission, "formation tune")
    if mission.law.orientation is not None:
        raise TuneError(
            f"{source}: guidance.orientation: formation tune flies the laws (2) and (9); the "
            "oriented law's batches take no per-flight gain scale"
        )
    if mission.integrator != "rk4":
        raise TuneError(
            f"{source}: simulation.integrator: formation tune flies rk4, the mission asks for "
            f"{mission.integrator}"
        )
    lag_flags = (args.lag_speed_s, args.lag_turn_rate_s, args.lag_max_acceleration_m_s2)
    if args.model == "jsbsim":
        if mission.aircraft is None:
            raise TuneError(
                f"--model jsbsim: {source} has no aircraft section (only --model unicycle-lag "
                "with --lag-speed-s and --lag-turn-rate-s can fly it)"
            )
        if any(v is not None for v in lag_flags):
            raise TuneError("--lag-*: only --model unicycle-lag flies lags (JSBSim has its own)")
        lags: tuple[ActuatorLag, ...] = ()
    else:
        lags = _lags(args, mission, source)
    settings = TuneSettings(args.model, args.budget, args.starts, args.seed, lags)
    dimensions = len(tuned_names(mission))
    least = minimum_budget_flights(dimensions, settings.flights_per_candidate)
    if args.budget < least:
        raise TuneError(
            f"--budget: {args.budget} flights is too few: the coarse grid is 3^{dimensions} "
            f"candidates x {settings.flights_per_candidate} flights ({args.starts} starts x "
            f"{max(1, len(lags))} lags) = {least} flights (give --budget >= {least} or fewer "
            "--starts)"
        )
    return settings


def _lags(args: argparse.Namespace, mission: Mission, source: str) -> tuple[ActuatorLag, ...]:
    """The aircraft's measured lags, or the one lag the --lag-* flags give."""
    model = None if mission.aircraft is None else mission.aircraft.model
    known = AIRFRAME_LAGS.get(model) if model is not None else None
    if known is None and (args.lag_speed_s is None or args.lag_turn_rate_s is None):
        where = f"aircraft.model {model}" if model else "no aircraft section"
        raise TuneError(
            f"--model unicycle-lag: {source} has {where}, whose lags are not measured "
            f"(known: {sorted(AIRFRAME_LAGS)}): give --lag-speed-s and --lag-turn-rate-s "
            "(benchmarks/measure_lags.py measures them)"
        )
    for flag, value in (
        ("--lag-speed-s", args.lag_speed_s),
        ("--lag-turn-rate-s", args.lag_turn_rate_s),
        ("--lag-max-acceleration-m-s2", args.lag_max_acceleration_m_s2),
    ):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise TuneError(f"{flag}: must be positive and finite, got {value}")
    speed_s, turn_s, accel = args.lag_speed_s, args.lag_turn_rate_s, args.lag_max_acceleration_m_s2
    if known is not None:
        if speed_s is None and turn_s is None and accel is None:
            return known
        nominal = known[0]
        speed_s = nominal.speed_time_constant_s if speed_s is None else speed_s
        turn_s = nominal.turn_rate_time_constant_s if turn_s is None else turn_s
        accel = nominal.max_acceleration_m_s2 if accel is None else accel
    return (ActuatorLag(speed_s, turn_s, accel),)


def tune_command(args: argparse.Namespace) -> int:
    """Tune, print the table, write the tuned mission; 2 on bad input, 130 if interrupted."""
    try:
        mission = load_mission(args.mission)
        settings = check_arguments(args, mission)
        out = (
            args.out
            if args.out is not None
            else Path("runs") / f"tune-{mission.name}" / f"{mission.name}-tuned.yaml"
        )
        if out.resolve() == Path(args.mission).resolve():
            raise TuneError(f"--out: {out} is the mission itself: the tuned copy goes elsewhere")
        text = Path(args.mission).read_text(encoding="utf-8")
        data = yaml.safe_load(text)
        executor = make_executor(args.scheduler, args.workers)
    except StudyError as err:
        logger.error("%s", err)
        return 2
    try:
        design = designed_gains(mission, args.cache_dir)
        start = mission_gains(mission)
        budget_candidates = settings.budget_flights // settings.flights_per_candidate
        logger.info(
            "tuning %s on %s: %s from %s, up to %d candidates x %d flights, flown on %s",
            mission.name,
            settings.model,
            ", ".join(start),
            ", ".join(f"{v:g}" for v in start.values()),
            budget_candidates,
            settings.flights_per_candidate,
            executor.description,
        )
        progress = Progress(budget_candidates * settings.flights_per_candidate, 0)
        tuner = Tuner(mission, data, design, settings, executor, progress)
        evaluations = search(start, budget_candidates, tuner.evaluate)
        progress.update([], final=True)
    except KeyboardInterrupt:
        logger.warning("interrupted: nothing written (a tune does not resume)")
        return 130
    finally:
        executor.close()
    before, after = evaluations[0], best(evaluations)
    print(format_table(mission, settings, before, after, len(evaluations), tuner.flown))
    out.parent.mkdir(parents=True, exist_ok=True)
    header = (
        f"# Tuned by `formation tune {args.mission} --model {settings.model} --budget "
        f"{settings.budget_flights} --starts {settings.starts} --seed {settings.seed}`:\n# "
        + ", ".join(f"{k} {before.gains[k]:g} -> {after.gains[k]:g}" for k in after.gains)
        + f";\n# worst convergence over the starts {_seconds(before.worst_convergence_s)} -> "
        f"{_seconds(after.worst_convergence_s)} on {settings.model}.\n"
    )
    tuned, kept = tuned_mission_text(text, data, after.gains, header)
    out.write_text(tuned, encoding="utf-8")
    load_mission(out)  # the copy must load: a MissionError here is a bug, shown as such
    if not kept:
        logger.warning("%s: written from the mission's data: its comments are not kept", out)
    table = out.with_name(out.stem + "-search.csv")
    write_search(table, evaluations)
    figure = out.with_name(out.stem + "-search.png")
    plot_search(figure, evaluations, f"formation tune {mission.name} ({settings.model})")
    print(f"tuned mission      {out}")
    print(f"search             {table}, {figure}")
    return 0


def _seconds(value: float) -> str:
    if math.isnan(value):
        return "-"
    return "not all" if math.isinf(value) else f"{value:.1f} s"


def format_table(
    mission: Mission,
    settings: TuneSettings,
    before: Evaluation,
    after: Evaluation,
    candidates: int,
    flights: int,
) -> str:
    """The before/after table (Markdown)."""
    names = list(after.gains)
    head = (
        "| gains | "
        + " | ".join(names)
        + " | objective (s) | converged | settled | convergence median / worst (s) "
        "| overshoot (band) | turn-rate saturated |"
    )
    lines = [
        f"{mission.name}: {candidates} candidates, {flights} flights on {settings.model}, "
        f"{settings.starts} starts (seed {settings.seed})"
        + (f" x {len(settings.lags)} lags" if settings.lags else ""),
        "",
        head,
        "| --- |" + " ---: |" * (len(names) + 6),
    ]
    for label, e in (("mission's", before), ("tuned", after)):
        cells = [f"{e.gains[n]:g}" for n in names]
        cells += [
            f"{e.objective_s:.1f}",
            f"{e.converged_fraction:.0%}",
            f"{e.settled_fraction:.0%}",
            f"{e.median_convergence_s:.1f} / {_seconds(e.worst_convergence_s).removesuffix(' s')}",
            f"{e.max_overshoot:.2f}",
            f"{e.max_saturated_fraction:.1%}",
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_search(path: Path, evaluations: list[Evaluation]) -> None:
    """One row per candidate: its gains, objective and what its flights did."""
    names = list(evaluations[0].gains)
    columns = [
        "index",
        "phase",
        *names,
        "objective_s",
        "converged_fraction",
        "settled_fraction",
        "median_convergence_s",
        "worst_convergence_s",
        "max_overshoot",
        "max_saturated_fraction",
        "errors",
    ]
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for e in evaluations:
            errors = "; ".join(sorted({s.error for s in e.scores if s.error}))
            writer.writerow(
                [e.index, e.phase, *(repr(e.gains[n]) for n in names), repr(e.objective_s),
                 e.converged_fraction, e.settled_fraction, e.median_convergence_s,
                 e.worst_convergence_s, e.max_overshoot, e.max_saturated_fraction, errors]
            )  # fmt: skip

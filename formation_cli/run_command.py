"""``formation run MISSION``: the SITL fleet and one guidance process per UAV, end to end.

Starts the JSBSim fleet behind its MAVLink endpoints (``formation sitl`` in a child
process), then one ``formation guide`` process per UAV, follows the endpoints'
.tlogs to show progress (simulated time, formation error, worst neighbour-distance
error), stops at convergence plus a margin or at the mission's duration, ends every
process (Ctrl-C included), and writes runs/<mission>-<time>/ with every link's .tlog,
the nodes' command logs and logs, metrics.json and figures, then prints a summary.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import csv
import logging
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from formation_cli.compare_figures import plot_formation_error
from formation_cli.figures import plot_snapshots, plot_trajectories, snapshot_instants_s
from formation_cli.run_directory import new_run_directory, write_metrics
from formation_cli.run_figures import plot_altitude, plot_tracking
from guidance.frames import compass_rad_to_enu_yaw_rad, geodetic_to_enu_m
from guidance.gain_cache import designed_gains
from guidance.metrics import (
    CONVERGENCE_FRACTION,
    fit_formation,
    mission_run_metrics,
    neighbour_distances_m,
)
from guidance.mission import Mission, load_mission
from mavlink_bridge.logs.follower import AircraftLog, TlogFollower

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO_ROOT / "missions" / "j3cub-triangle.yaml"
SAMPLE_STEP_S = 0.5
"""Step of the resampled time series of the metrics and figures, s (simulated)."""


class RunError(RuntimeError):
    """A process of the run failed to start or died."""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``run`` to the ``formation`` command."""
    parser = subparsers.add_parser(
        "run",
        help="fly the mission end to end: SITL fleet + one guidance process per UAV",
        description="Start the mission's JSBSim fleet behind MAVLink endpoints and one "
        "`formation guide` process per UAV; show progress; stop at convergence plus a margin "
        "or at the mission's duration; write runs/<mission>-<time>/ (tlogs, metrics.json, "
        "figures) and print a summary. Exits 1 if the formation did not converge.",
    )
    parser.add_argument(
        "mission", type=Path, nargs="?", default=DEFAULT_MISSION, help="mission YAML file"
    )
    parser.add_argument("--profile", choices=("ardupilot", "velocity", "px4"), default="ardupilot")
    parser.add_argument("--neighbours", choices=("adsb", "telemetry"), default="adsb")
    parser.add_argument("--speedup", type=float, default=10.0, help="simulated s per wall s")
    parser.add_argument(
        "--margin-s", type=float, default=20.0, help="simulated s after convergence"
    )
    parser.add_argument("--duration-s", type=float, default=None, help="default: the mission's")
    parser.add_argument("--adsb-rate-hz", type=float, default=5.0)
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument("--cache-dir", type=Path, default=Path(".formation-cache/gains"))
    parser.add_argument("--wall-timeout-s", type=float, default=600.0)
    parser.add_argument(
        "--no-stop-at-convergence", action="store_true", help="run the whole duration"
    )
    parser.add_argument(
        "--gcs",
        metavar="CONNECTION",
        default=None,
        help="a ground station for the whole fleet, e.g. udpout:127.0.0.1:14550 "
        "(see formation sitl --gcs; default: off)",
    )
    parser.set_defaults(handler=run_command)


# ---------------------------------------------------------------- processes


def python_command(*args: str) -> list[str]:
    """A command line running this repository's modules with the current interpreter."""
    return [sys.executable, *args]


def child_env() -> dict[str, str]:
    """Environment of the child processes: this repository first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH", "")) if p)
    return env


def free_base_port(count: int, host: str = "127.0.0.1") -> int:
    """A base port with ``count`` consecutive free UDP ports after it."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind((host, 0))
            base = int(probe.getsockname()[1])
        if base + count > 65535:
            continue
        sockets = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise RunError(f"no {count} consecutive free UDP ports found")


def sitl_argv(
    mission: Path,
    base_port: int,
    speedup: float,
    tlog_dir: Path,
    adsb_rate_hz: float,
    duration_s: float,
    gcs: str | None = None,
) -> list[str]:
    """Command line of the SITL fleet: ``formation sitl`` in a child process."""
    flags = [
        "--base-port",
        str(base_port),
        "--speedup",
        f"{speedup:g}",
        "--tlog-dir",
        str(tlog_dir),
        "--adsb-rate-hz",
        f"{adsb_rate_hz:g}",
        "--duration-s",
        f"{duration_s:g}",
        *(["--gcs", gcs] if gcs is not None else []),
    ]
    return python_command("-m", "formation_cli.main", "sitl", str(mission), *flags)


@dataclass
class Child:
    """A started process and where its output goes."""

    name: str
    process: subprocess.Popen[bytes]
    log: IO[bytes] | None


def start_child(name: str, argv: list[str], log_path: Path, stdout_pipe: bool = False) -> Child:
    """Start a process; its stderr (and stdout unless piped) go to ``log_path``."""
    log = log_path.open("wb")
    process = subprocess.Popen(
        argv,
        cwd=REPO_ROOT,
        env=child_env(),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE if stdout_pipe else log,
        stderr=log,
        start_new_session=True,  # Ctrl-C reaches us only; we stop the children in order
    )
    logger.info("started %s (pid %d)", name, process.pid)
    return Child(name, process, log)


def stop_child(child: Child, timeout_s: float = 10.0) -> int | None:
    """SIGINT, then SIGKILL after ``timeout_s``; returns the exit status."""
    process = child.process
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            logger.warning("%s did not stop within %.0f s: killing it", child.name, timeout_s)
            process.kill()
            process.wait(timeout=timeout_s)
    if child.log is not None:
        child.log.close()
    if process.stdout is not None:
        process.stdout.close()
    return process.returncode


def read_sitl_announcement(child: Child, n: int, timeout_s: float) -> list[str]:
    """Connection strings from ``agent <i> sysid <i+1> udpout:...`` lines, up to ``ready``."""
    stream = child.process.stdout
    if stream is None:
        raise RunError("the SITL's stdout is not piped")
    strings: dict[int, str] = {}
    selector = selectors.DefaultSelector()
    selector.register(stream, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    buffer = b""
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise RunError(f"the SITL did not print 'ready' within {timeout_s:.0f} s")
            if child.process.poll() is not None and not selector.select(0):
                raise RunError(f"the SITL exited with status {child.process.returncode}")
            if not selector.select(min(remaining, 0.5)):
                continue
            chunk = os.read(stream.fileno(), 4096)
            if not chunk:
                raise RunError(f"the SITL closed its output (status {child.process.poll()})")
            buffer += chunk
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                words = line.decode("utf-8", "replace").split()
                if words == ["ready"]:
                    if len(strings) != n:
                        raise RunError(f"the SITL announced {len(strings)} aircraft, expected {n}")
                    return [strings[i] for i in range(n)]
                if len(words) == 5 and words[0] == "agent" and words[2] == "sysid":
                    strings[int(words[1])] = words[4]
    finally:
        selector.close()


def wait_for_guides(children: list[Child], logs: list[Path], timeout_s: float = 90.0) -> None:
    """Wait until every guidance process has loaded its mission and opened its link."""
    deadline = time.monotonic() + timeout_s
    pending = list(zip(children, logs, strict=True))
    while pending:
        if time.monotonic() > deadline:
            raise RunError(f"{pending[0][0].name} did not start within {timeout_s:.0f} s")
        for child, log in list(pending):
            if child.process.poll() is not None:
                raise RunError(f"{child.name} exited with status {child.process.returncode}")
            if log.exists() and "neighbours" in log.read_text(errors="replace"):
                pending.remove((child, log))
        time.sleep(0.1)


class HubThread:
    """The shared network relay (telemetry neighbours) on its own event loop."""

    def __init__(self) -> None:
        self.port: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._bound = threading.Event()
        self._thread = threading.Thread(target=self._main, name="shared-network", daemon=True)

    def _main(self) -> None:
        from mavlink_bridge.autopilot.shared_network import serve_hub

        async def _serve() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()

            def bound(port: int) -> None:
                self.port = port
                self._bound.set()

            await serve_hub("127.0.0.1", 0, self._stop, bound)

        asyncio.run(_serve())

    def start(self) -> int:
        self._thread.start()
        if not self._bound.wait(10.0) or self.port is None:
            raise RunError("the shared-network relay did not start")
        return self.port

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=5.0)


def guide_argv(
    mission: Path,
    agent: int,
    link: str,
    profile: str,
    neighbours: str,
    out: Path,
    cache_dir: Path,
    shared: str | None,
    heartbeat_timeout_s: float = 10.0,
) -> list[str]:
    """Command line of agent ``agent``'s guidance process."""
    argv = python_command(
        "-m",
        "formation_cli.main",
        "--log-level",
        "INFO",
        "guide",
        "--mission",
        str(mission),
        "--agent",
        str(agent),
        "--link",
        link,
        "--profile",
        profile,
        "--neighbours",
        neighbours,
        "--tlog",
        str(out / "tlogs" / f"guide-agent{agent}.tlog"),
        "--command-log",
        str(out / f"commands-agent{agent}.csv"),
        "--cache-dir",
        str(cache_dir),
        "--heartbeat-timeout-s",
        f"{heartbeat_timeout_s:g}",
    )
    if shared is not None:
        argv += ["--shared", shared]
    return argv


# ---------------------------------------------------------------- measurements


@dataclass(frozen=True, eq=False)
class FleetSeries:
    """The fleet's logs resampled on one grid of simulated time, agent axis second."""

    times_s: FloatArray
    """(T,) simulated time, s."""
    poses: FloatArray
    """(T, n, 3) east_m, north_m (mission ENU), ENU yaw rad."""
    altitude_m: FloatArray
    """(T, n) altitude MSL, m."""
    airspeed_m_s: FloatArray
    """(T, n) measured airspeed, m/s."""
    turn_rate_rad_s: FloatArray
    """(T, n) measured ENU turn rate (heading derivative), rad/s."""
    failsafe: FloatArray
    """(T, n) 1 while the endpoint reports its failsafe, else 0."""


def snapshot_positions(mission: Mission, logs: list[AircraftLog]) -> FloatArray | None:
    """(n, 2) latest mission-ENU positions, all predicted to the latest common time."""
    if any(not log.track for log in logs) or mission.aircraft is None:
        return None
    points = [log.track[-1] for log in logs]
    t = max(p.time_s for p in points)
    lat = np.array([p.latitude_rad for p in points])
    lon = np.array([p.longitude_rad for p in points])
    alt = np.array([p.altitude_msl_m for p in points])
    enu = geodetic_to_enu_m(lat, lon, alt, mission.aircraft.origin)[:, :2]
    dt = np.array([t - p.time_s for p in points])
    v = np.array([[p.velocity_east_m_s, p.velocity_north_m_s] for p in points])
    return np.asarray(enu + v * dt[:, None])


def formation_errors(mission: Mission, positions: FloatArray) -> tuple[float, float]:
    """(formation error / size, worst |d - d*| / d* over edges) of positions (n, 2)."""
    fixed = mission.scale_term is not None
    fit = fit_formation(positions, mission.formation, fit_scale=not fixed)
    lengths = neighbour_distances_m(positions, mission.graph)
    if fixed:
        assert mission.scale_term is not None
        desired = np.array(mission.scale_term.edge_distances_m)
    else:
        desired = mission.formation.edge_lengths_m(mission.graph) * float(fit.scale[0])
    return float(fit.relative_error[0]), float(np.max(np.abs(lengths - desired) / desired))


def resample(
    mission: Mission, logs: list[AircraftLog], until_s: float | None = None
) -> FleetSeries:
    """Resample every aircraft's track on a common grid of SAMPLE_STEP_S (up to ``until_s``)."""
    if mission.aircraft is None:
        raise RunError("the mission has no aircraft section")
    origin = mission.aircraft.origin
    start = max(log.track[0].time_s for log in logs)
    end = min(log.track[-1].time_s for log in logs)
    if until_s is not None and until_s > start:
        end = min(end, until_s)
    times = np.arange(start, end + 1e-9, SAMPLE_STEP_S)
    n = len(logs)
    poses = np.zeros((times.size, n, 3))
    altitude = np.zeros((times.size, n))
    airspeed = np.full((times.size, n), np.nan)
    turn = np.zeros((times.size, n))
    failsafe = np.zeros((times.size, n))
    for k, log in enumerate(logs):
        t = np.array([p.time_s for p in log.track])
        t, unique = np.unique(t, return_index=True)
        lat = np.array([p.latitude_rad for p in log.track])[unique]
        lon = np.array([p.longitude_rad for p in log.track])[unique]
        alt = np.array([p.altitude_msl_m for p in log.track])[unique]
        yaw = np.unwrap(
            compass_rad_to_enu_yaw_rad(np.array([p.heading_rad for p in log.track])[unique])
        )
        enu = geodetic_to_enu_m(lat, lon, alt, origin)
        poses[:, k, 0] = np.interp(times, t, enu[:, 0])
        poses[:, k, 1] = np.interp(times, t, enu[:, 1])
        yaw_t = np.interp(times, t, yaw)
        poses[:, k, 2] = np.mod(yaw_t + np.pi, 2 * np.pi) - np.pi
        altitude[:, k] = np.interp(times, t, alt)
        turn[:, k] = np.gradient(yaw_t, times) if times.size > 1 else 0.0
        if log.airspeed:
            a = np.array(log.airspeed)
            at, ai = np.unique(a[:, 0], return_index=True)
            airspeed[:, k] = np.interp(times, at, a[ai, 1])
        if log.failsafe:
            f = np.array(log.failsafe, dtype=float)
            idx = np.clip(np.searchsorted(f[:, 0], times, side="right") - 1, 0, len(f) - 1)
            failsafe[:, k] = f[idx, 1]
    return FleetSeries(times, poses, altitude, airspeed, turn, failsafe)


def read_command_log(path: Path, times_s: FloatArray) -> FloatArray:
    """(T, 2) commanded [v, omega] of one node on ``times_s`` (NaN where it did not steer)."""
    out = np.full((times_s.size, 2), np.nan)
    if not path.exists():
        return out
    rows: list[tuple[float, float, float]] = []
    with path.open(encoding="utf-8") as f:
        for row in csv.DictReader(f):
            with contextlib.suppress(ValueError):
                rows.append(
                    (float(row["time_s"]), float(row["speed_m_s"]), float(row["turn_rate_rad_s"]))
                )
    if not rows:
        return out
    data = np.array(sorted(rows))
    idx = np.searchsorted(data[:, 0], times_s, side="right") - 1
    valid = (idx >= 0) & (times_s - data[np.clip(idx, 0, None), 0] <= 0.5)
    out[valid] = data[idx[valid], 1:]
    return out


# ---------------------------------------------------------------- the command


@dataclass
class RunOutcome:
    """How the live part of a run ended."""

    reason: str
    sim_time_s: float
    wall_time_s: float
    converged_at_s: float | None


def _monitor(
    mission: Mission,
    followers: list[TlogFollower],
    children: list[Child],
    duration_s: float,
    margin_s: float,
    stop_at_convergence: bool,
    wall_timeout_s: float,
) -> RunOutcome:
    wall0 = time.monotonic()
    converged_since: float | None = None
    next_report = wall0
    sim_time = 0.0
    while True:
        time.sleep(0.25)
        logs = [f.poll() for f in followers]
        wall = time.monotonic() - wall0
        dead = [c for c in children if c.process.poll() is not None]
        if dead:
            names = ", ".join(f"{c.name} (status {c.process.returncode})" for c in dead)
            return RunOutcome(f"process ended: {names}", sim_time, wall, converged_since)
        positions = snapshot_positions(mission, logs)
        if positions is None:
            if wall > 60.0:
                return RunOutcome("no telemetry in the logs after 60 s", 0.0, wall, None)
            continue
        sim_time = min(log.latest_time_s or 0.0 for log in logs)
        error, worst_edge = formation_errors(mission, positions)
        if error < CONVERGENCE_FRACTION:
            converged_since = sim_time if converged_since is None else converged_since
        else:
            converged_since = None
        if time.monotonic() >= next_report:
            logger.info(
                "t = %6.1f s (wall %5.1f s): formation error %6.2f %% of size, worst "
                "neighbour distance error %6.2f %%",
                sim_time,
                wall,
                100 * error,
                100 * worst_edge,
            )
            next_report = time.monotonic() + 2.0
        if (
            stop_at_convergence
            and converged_since is not None
            and sim_time - converged_since >= margin_s
        ):
            return RunOutcome("converged", sim_time, wall, converged_since)
        if sim_time >= duration_s:
            return RunOutcome("mission duration reached", sim_time, wall, converged_since)
        if wall > wall_timeout_s:
            return RunOutcome("wall-clock timeout", sim_time, wall, converged_since)


def run_command(args: argparse.Namespace) -> int:
    """Fly the mission end to end; see the module docstring."""
    mission_path = Path(args.mission).resolve()
    mission = load_mission(mission_path)
    if mission.aircraft is None:
        logger.error("%s has no aircraft section: fly it with `formation sim`", mission_path)
        return 2
    design = designed_gains(mission, args.cache_dir)  # before the nodes, so they read the cache
    cache_dir = Path(args.cache_dir).resolve()
    duration = args.duration_s if args.duration_s is not None else mission.duration_s
    out = new_run_directory(args.runs_dir, mission.name).resolve()
    (out / "tlogs").mkdir()
    (out / "logs").mkdir()
    n = mission.agent_count
    children: list[Child] = []
    hub: HubThread | None = None
    outcome = RunOutcome("not started", 0.0, 0.0, None)
    interrupted = False
    try:
        # The guidance processes start first and wait for their autopilots, so the fleet
        # flies its first simulated second under guidance, from the mission's start poses
        # (started the other way round, it would cruise while the nodes load).
        base_port = free_base_port(n)
        expected = [f"udpout:127.0.0.1:{base_port + i}" for i in range(n)]
        shared = None
        if args.neighbours == "telemetry":
            hub = HubThread()
            shared = f"udpout:127.0.0.1:{hub.start()}"
        for i, link in enumerate(expected):
            argv = guide_argv(
                mission_path,
                i,
                link,
                args.profile,
                args.neighbours,
                out,
                cache_dir,
                shared,
                heartbeat_timeout_s=120.0,
            )
            children.append(
                start_child(f"guide agent {i}", argv, out / "logs" / f"guide-agent{i}.log")
            )
        wait_for_guides(children, [out / "logs" / f"guide-agent{i}.log" for i in range(n)])
        sitl = start_child(
            "sitl",
            sitl_argv(
                mission_path,
                base_port,
                args.speedup,
                out / "tlogs",
                args.adsb_rate_hz,
                duration + 60.0,
                args.gcs,
            ),
            out / "logs" / "sitl.log",
            stdout_pipe=True,
        )
        children.append(sitl)
        links = read_sitl_announcement(sitl, n, timeout_s=60.0)
        if links != expected:
            raise RunError(f"the SITL serves {links}, the guidance expected {expected}")
        logger.info("%d guidance processes started; logs in %s", n, out / "logs")
        followers = [TlogFollower(out / "tlogs" / f"sysid{i + 1}.tlog", i + 1) for i in range(n)]
        outcome = _monitor(
            mission,
            followers,
            children,
            duration,
            args.margin_s,
            not args.no_stop_at_convergence,
            args.wall_timeout_s,
        )
    except RunError as err:
        logger.error("%s (logs in %s)", err, out / "logs")
        outcome = RunOutcome(f"failed: {err}", outcome.sim_time_s, outcome.wall_time_s, None)
    except KeyboardInterrupt:
        interrupted = True
        outcome = RunOutcome("interrupted (Ctrl-C)", outcome.sim_time_s, outcome.wall_time_s, None)
    finally:
        # Guidance first (so steering stops while the fleet is still served), then the SITL.
        sitls = [c for c in children if c.name == "sitl"]
        guides = [c for c in children if c.name != "sitl"]
        for group in (guides, sitls):
            for child in group:
                if child.process.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        child.process.send_signal(signal.SIGINT)
            for child in group:
                status = stop_child(child)
                logger.debug("%s ended with status %s", child.name, status)
        if hub is not None:
            hub.stop()
    logger.info("stopped: %s", outcome.reason)
    logs = [TlogFollower(out / "tlogs" / f"sysid{i + 1}.tlog", i + 1).poll() for i in range(n)]
    if any(len(log.track) < 2 for log in logs):
        logger.error("not enough telemetry in %s to evaluate the run", out / "tlogs")
        return 130 if interrupted else 1
    metrics = evaluate_run(mission, logs, out, design.gamma, outcome, args)
    print_summary(mission, metrics, out)
    if interrupted:
        return 130
    return 0 if metrics["convergence_time_s"] is not None else 1


def evaluate_run(
    mission: Mission,
    logs: list[AircraftLog],
    out: Path,
    gamma: float,
    outcome: RunOutcome,
    args: argparse.Namespace,
) -> dict[str, Any]:
    """Metrics and figures of a finished run, from its logs alone."""
    # Up to the moment the run was stopped: afterwards the guidance is shutting down.
    series = resample(mission, logs, outcome.sim_time_s if outcome.sim_time_s > 0 else None)
    n = mission.agent_count
    commands = np.stack(
        [read_command_log(out / f"commands-agent{i}.csv", series.times_s) for i in range(n)], axis=1
    )
    directions = np.broadcast_to(
        mission.plan.directions(np.zeros(n, dtype=np.int64)), (series.times_s.size, n, 2)
    )
    speeds = np.where(np.isnan(series.airspeed_m_s), mission.law.speed_m_s, series.airspeed_m_s)
    metrics, fit = mission_run_metrics(
        mission, series.times_s, series.poses, speeds, np.asarray(directions)
    )
    achieved = np.stack([series.airspeed_m_s, series.turn_rate_rad_s], axis=-1)
    steering = ~np.isnan(commands[..., 0])
    tracking: dict[str, list[float | None]] = {"airspeed_rms_m_s": [], "turn_rate_rms_rad_s": []}
    for i in range(n):
        mask = steering[:, i] & ~np.isnan(achieved[:, i, 0])
        for key, axis in (("airspeed_rms_m_s", 0), ("turn_rate_rms_rad_s", 1)):
            if mask.any():
                diff = commands[mask, i, axis] - achieved[mask, i, axis]
                tracking[key].append(float(np.sqrt(np.mean(diff**2))))
            else:
                tracking[key].append(None)
    title = f"{mission.name} over MAVLink ({args.profile} profile, {args.neighbours} neighbours)"
    t = series.times_s - series.times_s[0]
    plot_trajectories(out / "trajectories.png", t, series.poses, mission.graph, title)
    conv = (
        None
        if metrics.convergence_time_s is None
        else metrics.convergence_time_s - series.times_s[0]
    )
    instants = snapshot_instants_s(float(t[-1]), conv)
    plot_snapshots(out / "snapshots.png", t, series.poses, mission.graph, title, instants)
    plot_formation_error(
        out / "formation_error.png",
        {"over MAVLink": (t, fit.relative_error)},
        title,
        bands=(CONVERGENCE_FRACTION,),
    )
    plot_tracking(out / "tracking.png", t, commands, achieved, title)
    plot_altitude(
        out / "altitude.png",
        t,
        series.altitude_m,
        mission.aircraft.altitude_msl_m if mission.aircraft else None,
        title,
    )
    lengths = neighbour_distances_m(series.poses[-1, :, :2], mission.graph)
    result: dict[str, Any] = {
        "mission": mission.name,
        "mission_hash": mission.content_hash,
        "profile": args.profile,
        "neighbours": args.neighbours,
        "speedup": args.speedup,
        "gamma_per_s": gamma,
        "stopped": outcome.reason,
        "wall_time_s": outcome.wall_time_s,
        "time_origin": "convergence_time_s and the figures count from sim_start_s, the "
        "first telemetry in the logs (when the guidance asked for its streams)",
        "sim_start_s": float(series.times_s[0]),
        "sim_end_s": float(series.times_s[-1]),
        **metrics.as_dict(),
        "edge_lengths_m": lengths.tolist(),
        "max_altitude_deviation_m": float(
            np.max(np.abs(series.altitude_m - mission.aircraft.altitude_msl_m))
        )
        if mission.aircraft
        else None,
        "failsafe_fraction": float(series.failsafe.mean()),
        **tracking,
    }
    if metrics.convergence_time_s is not None:
        result["convergence_time_s"] = metrics.convergence_time_s - float(series.times_s[0])
    write_metrics(out, result)
    return result


def print_summary(mission: Mission, metrics: dict[str, Any], out: Path) -> None:
    """The summary table of a run (command output)."""
    conv = metrics["convergence_time_s"]
    rows = [
        ("mission", f"{mission.name} ({mission.agent_count} agents)"),
        ("profile / neighbours", f"{metrics['profile']} / {metrics['neighbours']}"),
        ("stopped", metrics["stopped"]),
        (
            "simulated",
            f"{metrics['sim_end_s'] - metrics['sim_start_s']:.1f} s in "
            f"{metrics['wall_time_s']:.1f} s wall",
        ),
        ("converged (<1 % size)", "never" if conv is None else f"{conv:.1f} s"),
        (
            "formation error",
            f"{metrics['formation_error_m']:.3g} m "
            f"({100 * metrics['formation_error_fraction']:.3g} % "
            f"of {metrics['formation_size_m']:.1f} m)",
        ),
        ("fitted scale", f"{metrics['fitted_scale']:.4f}"),
        ("max edge-length error", f"{100 * metrics['max_edge_length_error_fraction']:.3g} %"),
        ("max heading error", f"{metrics['max_heading_error_deg']:.3g} deg"),
        ("max speed error", f"{100 * metrics['max_speed_error_fraction']:.3g} % of c"),
        ("results", str(out)),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    print(f"{'agent':<6}{'airspeed rms (m/s)':>20}{'turn rate rms (rad/s)':>24}")
    for i in range(mission.agent_count):
        a = metrics["airspeed_rms_m_s"][i]
        w = metrics["turn_rate_rms_rad_s"][i]
        print(f"{i:<6}{'-' if a is None else f'{a:.3f}':>20}{'-' if w is None else f'{w:.4f}':>24}")

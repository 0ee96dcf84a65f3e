"""The processes of ``formation run``: started in order, watched, and ended, Ctrl-C included.

:func:`fly` starts one ``formation guide`` per UAV and waits until each has printed that
it is loaded and waiting for its autopilot (:mod:`formation_cli.guide_lines`), so that
the fleet flies its first simulated second under guidance from the mission's start poses;
then ``formation sitl`` (the JSBSim fleet behind its MAVLink endpoints), whose agent lines
and ``ready`` line give the links; then it waits for every guide's ready line, ``agent I
steering``. With telemetry neighbours the shared-network relay runs on a thread of this
process. Progress (simulated time, formation error, worst neighbour-distance error) comes
from following the endpoints' tlogs (:class:`~mavlink_bridge.logs.follower.TlogFollower`)
and the run stops at convergence plus a margin, at the mission's duration, at a
wall-clock timeout, when a process ends, or at Ctrl-C. Every process is then ended: the
SITL first, so that its logs end while the guidance still steers (the metrics, computed
afterwards from those logs, are of the guided flight), then the guidance processes; each
gets SIGINT and, after a timeout, SIGKILL. Child processes run in sessions of their own,
so a Ctrl-C reaches this process only and they are stopped in that order.

Every child's stdout and stderr go to RUN_DIR/logs/<name>.log; stdout is read line by
line on a thread (and copied to the log) to see the announcements.

A SITL that exits by itself with a failure (killed, crashed) ends the run, unless
``--sitl-restarts N`` allows starting it again: on the same ports, as a rebooted autopilot
(boot clock from 0, not in the steering mode, streaming nothing until asked). The nodes
see the reboot and stop steering, as they must with a real autopilot; this process, which
owns the simulator, then acts as its ground station and selects the steering mode on
every aircraft (:class:`~mavlink_bridge.companion.mode_select.ModeSelector` through the
restarted SITL's ``--gcs`` port), and the nodes resume. The crashed session's endpoint
logs are kept as RUN_DIR/tlogs/sitl-session<K>-sysid<N>.tlog; the run is scored on the
last session's sysid<N>.tlog.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TypeVar

import numpy as np
from numpy.typing import NDArray

from closed_loop.mavlink_memory import memory_network
from closed_loop.mission_fleet import enu_state
from formation_cli.guide_lines import GuideState, parse_guide_line
from formation_cli.sitl_command import READY_LINE, STOPPED_LINE
from guidance.frames import geodetic_to_enu_m
from guidance.gain_record import GainDesign
from guidance.metrics import (
    CONVERGENCE_FRACTION,
    ConvergenceWatch,
    fit_formation,
    neighbour_distances_m,
)
from guidance.mission import Mission
from guidance.node import Decision
from mavlink_bridge.autopilot.shared_network import SharedFaults
from mavlink_bridge.companion.mode_select import ModeSelector
from mavlink_bridge.companion.profiles import ProfileName
from mavlink_bridge.companion.transport import CommandLog
from mavlink_bridge.logs.follower import LiveAircraft, TlogFollower
from mavlink_bridge.network.faults import fault_generator, link_channels
from mavlink_bridge.wire.signing import SigningConfig, current_signing_timestamp, load_key

logger = logging.getLogger(__name__)

MODE_SELECT_DRAIN_S = 0.2
"""Wall time the ground station reads answers between two rounds of DO_SET_MODE, s."""
REALTIME_SITL_SLACK_S = 600.0
"""Simulated time a free-running SITL may fly past the mission's duration before it stops
by itself (the run stops it first; this only bounds one left orphaned), s. A restarted SITL
flies on while the run selects the steering mode (which took 14 s of wall time, 112 s of
simulated time at 8x, past the 60 s this used to be, while its reading never stopped)."""

FloatArray = NDArray[np.float64]
T = TypeVar("T")

REPO_ROOT = Path(__file__).resolve().parent.parent
GUIDE_LOAD_TIMEOUT_S = 90.0
"""Wall time a guidance process may take to load its mission and gains, s."""
SITL_READY_TIMEOUT_S = 60.0
"""Wall time the SITL may take to build its fleet and bind its ports, s."""
LOWEST_BASE_PORT = 10_000
"""Lowest base port free_base_port draws (below it: well-known and registered services)."""
STEERING_TIMEOUT_S = 60.0
"""Wall time from the SITL's ready line to every guide's first steering command, s."""
NO_TELEMETRY_TIMEOUT_S = 60.0
"""Wall time after which a run whose logs hold no telemetry of some aircraft stops, s."""
MONITOR_PERIOD_S = 0.25
"""Wall time between looks at the logs, s."""
PROGRESS_PERIOD_S = 2.0
"""Wall time between progress lines, s."""
STOP_TIMEOUT_S = 10.0
"""Wall time a process has to exit after SIGINT before it is killed, s."""
MODE_SELECT_TIMEOUT_S = 30.0
"""Wall time for every aircraft of a restarted SITL to accept the steering mode, s."""
GUIDE_HEARTBEAT_TIMEOUT_S = 120.0
"""The guides' wait for their autopilot's first HEARTBEAT (the SITL starts after them), s."""

EXIT_CONVERGED = 0
EXIT_NOT_CONVERGED = 1
"""Also when a process failed: the run's results are written either way."""
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
"""128 + SIGINT, as a shell reports a Ctrl-C."""


class RunError(RuntimeError):
    """A process of the run failed to start or died."""


@dataclass(frozen=True)
class RunSettings:
    """How ``formation run`` flies a mission."""

    mission_path: Path
    """The mission file, absolute (the children are started from the repository root)."""
    profile: str
    """Steering profile of the guides: ardupilot, velocity or px4."""
    neighbours: str
    """Neighbour source of the guides: adsb or telemetry (through the shared relay)."""
    speedup: float
    """Simulated s per wall s of the SITL."""
    margin_s: float
    """Simulated time flown after convergence before stopping, s."""
    duration_s: float
    """Simulated time after which the run stops, converged or not, s."""
    adsb_rate_hz: float | None
    """ADS-B traffic report rate of the SITL, Hz; None: the mission's links.adsb_rate_hz,
    else the endpoint's default (ArduPilot's 1 Hz). Over UDP and in memory alike."""
    cache_dir: Path
    """Designed-gain cache the guides read, absolute."""
    wall_timeout_s: float
    """Wall time after which the run stops, s."""
    stop_at_convergence: bool = True
    """False: fly the whole duration."""
    gcs: str | None = None
    """Ground station connection of the SITL (see ``formation sitl --gcs``); None: off."""
    clock: str = "lockstep"
    """lockstep: the SITL steps when every guide has answered, and itself stops at
    convergence plus the margin on the simulated clock (a run is then the same whatever the
    machine's load); realtime: it runs at ``speedup`` and the monitor decides the stop."""
    network: str = "udp"
    """udp: processes and sockets (:func:`fly`); memory: one process (:func:`fly_in_memory`)."""
    seed: int = 0
    """Seed of the SITL's turbulence, ADS-B noise and (without a fault seed) link faults."""
    fault_flags: tuple[str, ...] = ()
    """The netem-style fault flags given (:mod:`formation_cli.fault_flags`), passed on to
    ``formation sitl``, which reads the mission's links.faults itself."""
    sitl_restarts: int = 0
    """udp: how many times a SITL that fails by itself is started again (then the steering
    mode is selected on every aircraft, as a ground station would); 0: the run ends."""


@dataclass
class RunOutcome:
    """How the live part of a run ended."""

    reason: str
    sim_time_s: float
    """Autopilot time the logs had reached (the slowest aircraft's), s."""
    wall_time_s: float
    """Wall time from the start of the monitoring to the stop, s."""
    converged_at_s: float | None
    """Autopilot time since which the live formation error stayed below 1 %, s."""
    interrupted: bool = False
    """Stopped by Ctrl-C."""
    faults: dict[str, dict[str, int]] = field(default_factory=dict)
    """What the fault injection did, by channel ("autopilot agent 0 down", ...): the
    counts of :class:`mavlink_bridge.network.faults.FaultCounters` (over UDP, as the SITL
    reported them in logs/sitl-faults.json)."""


def exit_status(outcome: RunOutcome, converged: bool) -> int:
    """``formation run``'s exit status: 130 after Ctrl-C, else 0 if converged, else 1."""
    if outcome.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_CONVERGED if converged else EXIT_NOT_CONVERGED


# ---------------------------------------------------------------- command lines


def python_command(*args: str) -> list[str]:
    """A command line running this repository's modules with the current interpreter."""
    return [sys.executable, *args]


def child_env() -> dict[str, str]:
    """Environment of the child processes: this repository first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH", "")) if p)
    return env


def free_base_port(count: int, host: str = "127.0.0.1") -> int:
    """A base port with ``count`` consecutive free UDP ports after it.

    Drawn below the kernel's ephemeral range: the ports are free when probed but bound only
    later by the SITL, and meanwhile every socket bound to port 0 (each guide's, the relay's)
    gets an ephemeral one, which once took a port of the window and the SITL failed to start.
    """
    first_ephemeral = first_ephemeral_port()
    rng = random.Random()
    for _ in range(200):
        if first_ephemeral - count > LOWEST_BASE_PORT:
            base = rng.randrange(LOWEST_BASE_PORT, first_ephemeral - count)
        else:  # no room below the ephemeral range: take the kernel's pick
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


def first_ephemeral_port() -> int:
    """The lowest port the kernel hands out to sockets bound to port 0 (Linux's range, else
    the IANA dynamic range's start)."""
    try:
        text = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text(encoding="ascii")
        return int(text.split()[0])
    except (OSError, ValueError, IndexError):
        return 49152


def autopilot_for_profile(profile: str) -> str:
    """The SITL personality a profile is tested against: px4 flies the PX4 one."""
    return "px4" if profile == "px4" else "ardupilot"


def sitl_argv(
    mission: Path,
    base_port: int,
    speedup: float,
    tlog_dir: Path,
    adsb_rate_hz: float | None,
    duration_s: float,
    gcs: str | None = None,
    clock: str = "realtime",
    stop_margin_s: float | None = None,
    autopilot: str = "ardupilot",
    extra: Sequence[str] = (),
) -> list[str]:
    """Command line of the SITL fleet: ``formation sitl`` in a child process; ``autopilot``
    is the endpoints' personality (px4 for the px4 profile); ``extra``: more flags (the
    seed, the fault flags). ``adsb_rate_hz`` None leaves the rate to the SITL (the
    mission's links.adsb_rate_hz, else its default)."""
    flags = [
        "--clock",
        clock,
        *(
            ["--stop-at-convergence-margin-s", f"{stop_margin_s:g}"]
            if stop_margin_s is not None
            else []
        ),
        "--base-port",
        str(base_port),
        "--speedup",
        f"{speedup:g}",
        "--tlog-dir",
        str(tlog_dir),
        *(["--adsb-rate-hz", f"{adsb_rate_hz:g}"] if adsb_rate_hz is not None else []),
        "--duration-s",
        f"{duration_s:g}",
        *(["--gcs", gcs] if gcs is not None else []),
        *(["--autopilot", autopilot] if autopilot != "ardupilot" else []),
        *extra,
    ]
    return python_command("-m", "formation_cli.main", "sitl", str(mission), *flags)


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
    """Command line of agent ``agent``'s guidance process (tlog and command log in ``out``)."""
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


# ---------------------------------------------------------------- processes


class OutputLines:
    """A child's stdout, read line by line on a thread, copied to its log and kept."""

    def __init__(self, stream: IO[bytes], log: IO[bytes]) -> None:
        self._lines: list[str] = []
        self._closed = False
        self._changed = threading.Condition()
        self._thread = threading.Thread(
            target=self._read, args=(stream, log), name="child-stdout", daemon=True
        )
        self._thread.start()

    def _read(self, stream: IO[bytes], log: IO[bytes]) -> None:
        try:
            for raw in iter(stream.readline, b""):
                log.write(raw)
                log.flush()
                with self._changed:
                    self._lines.append(raw.decode("utf-8", "replace").rstrip("\r\n"))
                    self._changed.notify_all()
        finally:
            with self._changed:
                self._closed = True
                self._changed.notify_all()

    @property
    def closed(self) -> bool:
        """Whether the stream has ended (the child closed its stdout: it is exiting)."""
        with self._changed:
            return self._closed

    def wait_for(self, found: Callable[[Sequence[str]], T | None], timeout_s: float) -> T | None:
        """``found(lines so far)`` once it is not None; None if the stream closed first or
        ``timeout_s`` (wall) passed."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                result = found(self._lines)
                if result is not None:
                    return result
                remaining = deadline - time.monotonic()
                if self._closed or remaining <= 0:
                    return None
                self._changed.wait(remaining)

    def join(self, timeout_s: float) -> None:
        """Wait for the end of the stream (the child exited)."""
        self._thread.join(timeout_s)


@dataclass
class Child:
    """A started process, its log and its stdout lines."""

    name: str
    process: subprocess.Popen[bytes]
    log: IO[bytes]
    output: OutputLines

    def failure(self) -> str:
        """Why it stopped answering: its exit status, or that it is still running."""
        status = self.process.poll()
        return (
            f"{self.name} is still running"
            if status is None
            else (f"{self.name} exited with status {status}")
        )


def sigint_default() -> None:
    """In the child before exec: SIGINT back to its default, so that Python installs its
    Ctrl-C handler there. A run started in the background by a shell script inherits
    SIGINT ignored, and so would its children: they then ignored the SIGINT that stops
    them (stop_child), lost their graceful stop and were killed after the timeout."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_child(name: str, argv: list[str], log_path: Path) -> Child:
    """Start a process in a session of its own, SIGINT at its default (the signal that
    stops it); its stdout and stderr go to ``log_path``."""
    log = log_path.open("ab")  # appended by the child (stderr) and the reader (stdout)
    process = subprocess.Popen(
        argv,
        cwd=REPO_ROOT,
        env=child_env(),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=log,
        start_new_session=True,  # Ctrl-C reaches us only; we stop the children in order
        preexec_fn=sigint_default,
    )
    assert process.stdout is not None  # piped just above
    logger.info("started %s (pid %d)", name, process.pid)
    return Child(name, process, log, OutputLines(process.stdout, log))


def _finish(child: Child, timeout_s: float) -> int | None:
    process = child.process
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        logger.warning("%s did not stop within %.0f s: killing it", child.name, timeout_s)
        process.kill()
        process.wait(timeout=timeout_s)
    child.output.join(timeout_s)
    child.log.close()
    if process.stdout is not None:
        process.stdout.close()
    return process.returncode


def _interrupt(child: Child) -> None:
    if child.process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            child.process.send_signal(signal.SIGINT)


def stop_child(child: Child, timeout_s: float = STOP_TIMEOUT_S) -> int | None:
    """SIGINT, then SIGKILL after ``timeout_s``; returns the exit status."""
    _interrupt(child)
    return _finish(child, timeout_s)


def stop_children(groups: Sequence[Sequence[Child]], timeout_s: float = STOP_TIMEOUT_S) -> None:
    """End each group in turn (SIGINT to all of a group, then wait for each); a second
    Ctrl-C meanwhile kills whatever still runs."""
    pending = [c for group in groups for c in group]
    try:
        for group in groups:
            for child in group:
                _interrupt(child)
            for child in group:
                status = _finish(child, timeout_s)
                pending.remove(child)
                logger.debug("%s ended with status %s", child.name, status)
    except KeyboardInterrupt:
        logger.warning("interrupted again: killing %s", ", ".join(c.name for c in pending))
        for child in pending:
            with contextlib.suppress(ProcessLookupError):
                child.process.kill()
        for child in pending:
            _finish(child, timeout_s)


def _reap(child: Child) -> None:
    """Wait for a child whose stdout has closed: the stream closes as the process exits,
    before its status can be read (bounded by STOP_TIMEOUT_S)."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        child.process.wait(STOP_TIMEOUT_S)


def read_sitl_announcement(child: Child, n: int, timeout_s: float) -> list[str]:
    """Connection strings from ``agent <i> sysid <i+1> CONNECTION`` lines, up to ``ready``."""

    def announced(lines: Sequence[str]) -> list[str] | None:
        if READY_LINE not in (line.strip() for line in lines):
            return None
        strings: dict[int, str] = {}
        for line in lines:
            words = line.split()
            if len(words) == 5 and words[0] == "agent" and words[2] == "sysid":
                strings[int(words[1])] = words[4]
        return [strings.get(i, "") for i in range(max(n, len(strings)))]

    links = child.output.wait_for(announced, timeout_s)
    if links is None:
        if child.output.closed:
            _reap(child)
        if child.process.poll() is None:
            raise RunError(f"the SITL did not print {READY_LINE!r} within {timeout_s:.0f} s")
        raise RunError(
            f"the SITL exited with status {child.process.returncode} before printing "
            f"{READY_LINE!r}; the end of {child.log.name}:\n{_log_tail(Path(child.log.name))}"
        )
    if len(links) != n or "" in links:
        raise RunError(f"the SITL announced {len(links)} aircraft, expected {n}")
    return links


def _log_tail(path: Path, lines: int = 12) -> str:
    """The last ``lines`` lines of a child's log (what it said before it stopped)."""
    try:
        return "\n".join(path.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:])
    except OSError as err:
        return f"(unreadable: {err.strerror or err})"


def wait_for_guides(
    children: Sequence[Child], state: GuideState, timeout_s: float, sitl: Child | None = None
) -> None:
    """Wait until every guidance process has printed its line of ``state``; with ``sitl``,
    not past that simulator's end (a lockstep flight shorter than the guidance takes to
    engage ends before it steers: waiting on would only run out the timeout)."""
    deadline = time.monotonic() + timeout_s
    what = "load" if state is GuideState.WAITING else "steer"

    def printed(lines: Sequence[str]) -> bool | None:
        return any((p := parse_guide_line(line)) and p.state is state for line in lines) or None

    for child in children:
        while (
            child.output.wait_for(printed, min(MONITOR_PERIOD_S, deadline - time.monotonic()))
            is None
        ):
            if sitl is not None and sitl.output.closed:
                _reap(sitl)
                raise RunError(
                    f"{sitl.failure()} before {child.name} began to {what} (a flight too "
                    f"short for the guidance to engage, or the simulator failed: its log)"
                )
            if child.output.closed or time.monotonic() >= deadline:
                raise RunError(
                    f"{child.name} did not {what} within {timeout_s:.0f} s ({child.failure()})"
                )
    logger.debug("every guidance process: %s", state.name.lower())


class HubThread:
    """The shared network relay (telemetry neighbours) on its own event loop."""

    def __init__(self, faults: SharedFaults | None = None) -> None:
        """``faults``: the shared network's faults (None: none)."""
        self.faults = faults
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

            await serve_hub("127.0.0.1", 0, self._stop, bound, self.faults)

        asyncio.run(_serve())

    def start(self) -> int:
        """Start the relay; returns its UDP port."""
        self._thread.start()
        if not self._bound.wait(10.0) or self.port is None:
            raise RunError("the shared-network relay did not start")
        return self.port

    def stop(self) -> None:
        """Stop the relay and wait for its thread."""
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=5.0)


# ---------------------------------------------------------------- progress


def snapshot_positions(mission: Mission, logs: Sequence[LiveAircraft]) -> FloatArray | None:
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
    fit = fit_formation(positions, mission.formation, fit_scale=mission.scale_term is None)
    lengths = neighbour_distances_m(positions, mission.graph)
    if mission.scale_term is not None:
        desired = np.array(mission.scale_term.edge_distances_m)
    else:
        desired = mission.formation.edge_lengths_m(mission.graph) * float(fit.scale[0])
    return float(fit.relative_error[0]), float(np.max(np.abs(lengths - desired) / desired))


@dataclass
class Progress:
    """What the monitor has seen so far (kept when a Ctrl-C cuts it short)."""

    wall_start_s: float = field(default_factory=time.monotonic)
    sim_time_s: float = 0.0
    converged_since_s: float | None = None

    def wall_s(self) -> float:
        """Wall time since monitoring began, s."""
        return time.monotonic() - self.wall_start_s

    def outcome(self, reason: str, interrupted: bool = False) -> RunOutcome:
        """The outcome of a run stopped now for ``reason``."""
        return RunOutcome(
            reason, self.sim_time_s, self.wall_s(), self.converged_since_s, interrupted
        )


def sitl_stop_reason(sitl: Child) -> str:
    """Why a SITL that exited by itself stopped, from its ``stopped REASON`` line."""
    sitl.output.join(STOP_TIMEOUT_S)

    def stopped(lines: Sequence[str]) -> str | None:
        for line in reversed(lines):
            words = line.split()
            if len(words) == 2 and words[0] == STOPPED_LINE:
                return words[1]
        return None

    word = sitl.output.wait_for(stopped, 0.0)
    return {"converged": "converged", "duration": "mission duration reached"}.get(
        word or "", f"SITL stopped ({word or 'no reason given'})"
    )


def monitor(
    mission: Mission,
    followers: Sequence[TlogFollower],
    children: Sequence[Child],
    settings: RunSettings,
    progress: Progress,
    sitl: Child | None = None,
) -> RunOutcome:
    """Follow the logs until a reason to stop; log progress every PROGRESS_PERIOD_S."""
    next_report = time.monotonic()
    lockstep = settings.clock == "lockstep"
    while True:
        time.sleep(MONITOR_PERIOD_S)
        logs = [f.poll() for f in followers]
        dead = [c for c in children if c.process.poll() is not None]
        if lockstep and sitl in dead and sitl.process.returncode == 0:
            # In lockstep the SITL decides the stop, on the simulated clock.
            reason = sitl_stop_reason(sitl)
            progress.sim_time_s = min(f.poll().latest_time_s or 0.0 for f in followers)
            return progress.outcome(reason)
        if dead:
            return progress.outcome("process ended: " + ", ".join(c.failure() for c in dead))
        positions = snapshot_positions(mission, logs)
        if positions is None:
            if progress.wall_s() > NO_TELEMETRY_TIMEOUT_S:
                return progress.outcome(
                    f"no telemetry in the logs after {NO_TELEMETRY_TIMEOUT_S:.0f} s"
                )
            continue
        progress.sim_time_s = min(log.latest_time_s or 0.0 for log in logs)
        error, worst_edge = formation_errors(mission, positions)
        if error < CONVERGENCE_FRACTION:
            if progress.converged_since_s is None:
                progress.converged_since_s = progress.sim_time_s
        else:
            progress.converged_since_s = None
        if time.monotonic() >= next_report:
            logger.info(
                "t = %6.1f s (wall %5.1f s): formation error %6.2f %% of size, worst "
                "neighbour distance error %6.2f %%",
                progress.sim_time_s,
                progress.wall_s(),
                100 * error,
                100 * worst_edge,
            )
            next_report = time.monotonic() + PROGRESS_PERIOD_S
        since = progress.converged_since_s
        if lockstep:
            pass  # the SITL stops by itself (converged or at the duration)
        elif (
            settings.stop_at_convergence
            and since is not None
            and progress.sim_time_s - since >= settings.margin_s
        ):
            return progress.outcome("converged")
        elif progress.sim_time_s >= settings.duration_s:
            return progress.outcome("mission duration reached")
        if progress.wall_s() > settings.wall_timeout_s:
            return progress.outcome("wall-clock timeout")


# ---------------------------------------------------------------- SITL restarts


def sitl_failed(sitl: Child, guides: Sequence[Child]) -> bool:
    """True when the SITL ended by itself with a failure (a signal or a non-zero status)
    while every guidance process still runs: what a restart can cure."""
    status = sitl.process.poll()
    return status is not None and status != 0 and all(g.process.poll() is None for g in guides)


def keep_session_logs(tlog_dir: Path, session: int, n: int) -> None:
    """Rename the endpoints' logs of a finished SITL session out of the way of the next
    (sitl-session<K>-sysid<N>.tlog: kept, not scored); a log that is not there is skipped."""
    for sysid in range(1, n + 1):
        path = tlog_dir / f"sysid{sysid}.tlog"
        if path.exists():
            path.rename(tlog_dir / f"sitl-session{session}-sysid{sysid}.tlog")


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port free on ``host`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


def select_steering_mode(
    gcs: tuple[str, int],
    n: int,
    profile: ProfileName,
    signing: SigningConfig | None,
    timeout_s: float = MODE_SELECT_TIMEOUT_S,
) -> ModeSelector:
    """As the SITL's ground station (its ``--gcs udpin:`` port at ``gcs``), select the
    steering mode on aircraft 1..n until each accepts or ``timeout_s`` of wall time."""
    selector = ModeSelector(range(1, n + 1), profile, signing)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((gcs[0], 0))
        sock.settimeout(0.05)
        deadline = time.monotonic() + timeout_s
        while not selector.done and time.monotonic() < deadline:
            for packet in selector.poll(time.monotonic()):
                sock.sendto(packet, gcs)
            # Drain what came (the router mirrors all telemetry here, so there is always
            # more: stop once every aircraft accepted, and go back to resending in time).
            resend_at = time.monotonic() + MODE_SELECT_DRAIN_S
            with contextlib.suppress(TimeoutError, ConnectionRefusedError):
                while not selector.done and time.monotonic() < resend_at:
                    data, sender = sock.recvfrom(65536)
                    if sender[:2] == gcs:
                        selector.receive(data)
    return selector


def restart_sitl(
    settings: RunSettings,
    mission: Mission,
    out: Path,
    argv_for: Callable[[str | None], list[str]],
    session: int,
    expected: list[str],
    sitls: list[Child],
) -> Child:
    """Start the SITL again on the same ports (appended to ``sitls`` as soon as it runs,
    so that the caller ends it whatever happens next) and select the steering mode on
    every aircraft (see the module docstring); raises RunError when it cannot."""
    n = mission.agent_count
    keep_session_logs(out / "tlogs", session, n)
    gcs_port = None if settings.gcs is not None else free_udp_port()
    gcs = settings.gcs if gcs_port is None else f"udpin:127.0.0.1:{gcs_port}"
    sitl = start_child(
        f"sitl (restart {session})", argv_for(gcs), out / "logs" / f"sitl-restart{session}.log"
    )
    sitls.append(sitl)
    links = read_sitl_announcement(sitl, n, SITL_READY_TIMEOUT_S)
    if links != expected:
        raise RunError(f"the restarted SITL serves {links}, the guidance expected {expected}")
    if gcs_port is None:
        logger.warning(
            "the restarted SITL's ground station is %s: select the steering mode there to "
            "resume the guidance",
            settings.gcs,
        )
        return sitl
    key_file = mission.links.signing_key_file if mission.links is not None else None
    signing = (
        SigningConfig(load_key(key_file), initial_timestamp=current_signing_timestamp())
        if key_file is not None
        else None
    )
    profile: ProfileName = "px4" if settings.profile == "px4" else "ardupilot"
    selector = select_steering_mode(("127.0.0.1", gcs_port), n, profile, signing)
    if not selector.done:
        raise RunError(
            f"the restarted SITL's aircraft {sorted(selector.pending)} did not accept the "
            f"steering mode within {MODE_SELECT_TIMEOUT_S:.0f} s ({selector.sent} DO_SET_MODE "
            f"sent, refused: {selector.refused or 'none'})"
        )
    logger.info("steering mode selected on all %d aircraft of the restarted SITL", n)
    return sitl


# ---------------------------------------------------------------- the run


def fly(settings: RunSettings, mission: Mission, out: Path) -> RunOutcome:
    """Fly ``mission`` with its processes; their logs and tlogs go to ``out``/logs, /tlogs.

    Returns how the run ended; never raises for a process that fails (the outcome says
    which and why) or for Ctrl-C (the outcome is marked interrupted). Every process
    started is ended before it returns.
    """
    (out / "tlogs").mkdir(exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    n = mission.agent_count
    shared_faults = None
    faults_config = mission.links
    if faults_config is not None and any(f.link == "shared" for f in faults_config.faults):
        # The same generator and spawn as the SITL's and the in-memory network's: the
        # relay draws from the shared channels, the SITL from the autopilot ones.
        rng = fault_generator(faults_config.fault_seed, settings.seed)
        shared_faults = SharedFaults(link_channels(faults_config.faults, n, rng))
    faults_json = out / "logs" / "sitl-faults.json"
    guides: list[Child] = []
    sitls: list[Child] = []
    hub: HubThread | None = None
    progress = Progress()
    outcome = progress.outcome("not started")
    try:
        base_port = free_base_port(n)
        expected = [f"udpout:127.0.0.1:{base_port + i}" for i in range(n)]
        shared = None
        if settings.neighbours == "telemetry":
            hub = HubThread(shared_faults)
            shared = f"udpout:127.0.0.1:{hub.start()}"
        for i, link in enumerate(expected):
            argv = guide_argv(
                settings.mission_path,
                i,
                link,
                settings.profile,
                settings.neighbours,
                out,
                settings.cache_dir,
                shared,
                heartbeat_timeout_s=GUIDE_HEARTBEAT_TIMEOUT_S,
            )
            guides.append(
                start_child(f"guide agent {i}", argv, out / "logs" / f"guide-agent{i}.log")
            )
        wait_for_guides(guides, GuideState.WAITING, GUIDE_LOAD_TIMEOUT_S)

        def argv_for(gcs: str | None) -> list[str]:
            return sitl_argv(
                settings.mission_path,
                base_port,
                settings.speedup,
                out / "tlogs",
                settings.adsb_rate_hz,
                # realtime: the run stops it, this bounds an orphaned SITL (with room for
                # a restarted one that keeps flying while the run selects its modes on a
                # loaded machine); lockstep: it stops itself at the duration (or at
                # convergence plus the margin)
                settings.duration_s
                + (REALTIME_SITL_SLACK_S if settings.clock == "realtime" else 0.0),
                gcs,
                settings.clock,
                settings.margin_s
                if settings.clock == "lockstep" and settings.stop_at_convergence
                else None,
                autopilot_for_profile(settings.profile),
                [
                    "--seed",
                    str(settings.seed),
                    "--faults-json",
                    str(faults_json),
                    *settings.fault_flags,
                ],
            )

        sitls.append(start_child("sitl", argv_for(settings.gcs), out / "logs" / "sitl.log"))
        links = read_sitl_announcement(sitls[0], n, SITL_READY_TIMEOUT_S)
        if links != expected:
            raise RunError(f"the SITL serves {links}, the guidance expected {expected}")
        wait_for_guides(guides, GuideState.STEERING, STEERING_TIMEOUT_S, sitls[0])
        logger.info("%d guidance processes steering; logs in %s", n, out / "logs")
        restarts = 0
        while True:
            followers = [
                TlogFollower(out / "tlogs" / f"sysid{i + 1}.tlog", i + 1) for i in range(n)
            ]
            progress = Progress()
            sitl = sitls[-1]
            outcome = monitor(mission, followers, [*guides, sitl], settings, progress, sitl)
            if restarts >= settings.sitl_restarts or not sitl_failed(sitl, guides):
                break
            restarts += 1
            logger.warning(
                "%s: restarting it on the same ports (%d of %d)",
                sitl.failure(),
                restarts,
                settings.sitl_restarts,
            )
            restart_sitl(settings, mission, out, argv_for, restarts, expected, sitls)
    except RunError as err:
        logger.error("%s (logs in %s)", err, out / "logs")
        outcome = progress.outcome(f"failed: {err}")
    except KeyboardInterrupt:
        outcome = progress.outcome("interrupted (Ctrl-C)", interrupted=True)
    finally:
        stop_children([sitls, guides])
        if hub is not None:
            hub.stop()
    outcome.faults = read_sitl_faults(faults_json)
    if shared_faults is not None:
        outcome.faults.update({k: c.as_dict() for k, c in shared_faults.counters.items()})
    for name, counts in outcome.faults.items():
        logger.info("faults on %s: %s", name, counts)
    logger.info("stopped: %s", outcome.reason)
    return outcome


def read_sitl_faults(path: Path) -> dict[str, dict[str, int]]:
    """What the SITL's fault injection did (its --faults-json); {} if it wrote nothing."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        logger.warning("%s: unreadable (%s): the faults injected are not reported", path, exc)
        return {}
    return {str(k): {str(n): int(c) for n, c in v.items()} for k, v in data.items()}


# ---------------------------------------------------------------- the run in memory


def fly_in_memory(
    settings: RunSettings,
    mission: Mission,
    design: GainDesign,
    out: Path,
    seed: int = 0,
    stage_designs: tuple[GainDesign, ...] | None = None,
) -> RunOutcome:
    """Fly ``mission`` on the in-memory network (one process, no sockets, the simulated
    clock): the same endpoints, links and bytes as over UDP, tlogs and command logs laid
    out as :func:`fly` lays them out, and the same stop rule, decided on the simulated
    clock, so the run is the same to the bit whatever the machine."""
    (out / "tlogs").mkdir(exist_ok=True)
    network = memory_network(
        mission,
        design,
        seed=seed,
        tlog_dir=out / "tlogs",
        link_settings={"profile": settings.profile, "neighbours": settings.neighbours},
        stage_designs=stage_designs,
        adsb_rate_hz=settings.adsb_rate_hz,
    )
    commands = [CommandLog(out / f"commands-agent{i}.csv") for i in range(mission.agent_count)]

    def log_decisions(agent: int, decisions: list[Decision]) -> None:
        for decision in decisions:
            commands[agent].write(decision)

    network.on_decisions = log_decisions
    assert mission.aircraft is not None  # run_command refuses missions without one
    origin = mission.aircraft.origin
    watch = ConvergenceWatch(mission, settings.margin_s)
    progress = Progress()
    next_check = [0.0]
    next_report = [time.monotonic()]
    reason = ["mission duration reached"]

    def stop(t_s: float) -> bool:
        if t_s < next_check[0] - 1e-9:
            return False
        next_check[0] = t_s + 0.1
        state = enu_state(network.fleet.fdm_fleet.state(), origin)  # type: ignore[attr-defined]
        stopping = watch.update(t_s, state.position_m[:, :2])
        progress.sim_time_s = t_s
        progress.converged_since_s = watch.converged_since_s
        if time.monotonic() >= next_report[0]:
            logger.info(
                "t = %6.1f s (wall %5.1f s): formation error %6.2f %% of size (in memory)",
                t_s,
                progress.wall_s(),
                100 * watch.error_fraction,
            )
            next_report[0] = time.monotonic() + PROGRESS_PERIOD_S
        if stopping and settings.stop_at_convergence:
            reason[0] = "converged"
            return True
        return False

    try:
        network.run(settings.duration_s, stop=stop)
    except KeyboardInterrupt:
        return progress.outcome("interrupted (Ctrl-C)", interrupted=True)
    finally:
        network.close()
        for log in commands:
            log.close()
    logger.info(
        "in memory: %.1f s simulated in %.1f s wall (%.1fx); stopped: %s",
        progress.sim_time_s,
        progress.wall_s(),
        progress.sim_time_s / max(progress.wall_s(), 1e-9),
        reason[0],
    )
    outcome = progress.outcome(reason[0])
    outcome.faults = {name: c.as_dict() for name, c in network.stats.channels.items()}
    for name, counts in outcome.faults.items():
        logger.info("faults on %s: %s", name, counts)
    return outcome

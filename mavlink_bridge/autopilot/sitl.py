"""The SITL runner: a whole fleet behind one UDP MAVLink endpoint per aircraft.

Ports and identities: aircraft ``i`` (0-based agent index) has system id ``i + 1``,
component 1, and listens on UDP ``base_port + i`` of ``host``. The default base port,
:data:`DEFAULT_BASE_PORT` = 15500, stays clear of the ports ground stations and
simulators use by default (QGroundControl/MAVProxy 14550, PX4 offboard 14540-14549 and
14580+, PX4 SITL 18570+, ArduPilot TCP 5760+). A client connects with
``udpout:HOST:PORT`` (pymavlink, MAVProxy) or ``udpout://HOST:PORT`` (MAVSDK) and must
send first (any valid message, e.g. its HEARTBEAT): the endpoint answers the last sender of
a valid packet, signed once a signed client has been seen, and rate-limits each source
(:mod:`mavlink_bridge.autopilot.peer_guard`).
With :attr:`SitlConfig.tcp_base_port` set, aircraft ``i`` also listens on TCP
``tcp_base_port + i`` (``tcp:HOST:PORT``, one client at a time as ArduPilot's TCP ports:
:mod:`mavlink_bridge.autopilot.tcp`); off by default.

Everything runs in one process and one event loop. The fleet is stepped at ``step_s`` of
simulated time, paced to real time times ``speedup`` (``math.inf``: as fast as possible).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from guidance.mission import LinkFault
from mavlink_bridge.autopilot.adsb import AdsbConfig, Traffic
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint, EndpointConfig, EndpointCounters
from mavlink_bridge.autopilot.gcs import GcsProtocol, open_gcs
from mavlink_bridge.autopilot.lockstep import Lockstep, LockstepStats, is_timesync_answer
from mavlink_bridge.autopilot.peer_guard import FloodLimit
from mavlink_bridge.autopilot.px4_personality import Px4Endpoint
from mavlink_bridge.autopilot.tcp import EndpointTcpServer
from mavlink_bridge.autopilot.udp import EndpointProtocol, UdpCounters, open_endpoint_socket
from mavlink_bridge.autopilot.vehicle import (
    AutopilotCommand,
    VehicleFleet,
    VehicleState,
    aircraft_states,
)
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.network.faults import FaultChannel, FaultCounters, link_channels
from mavlink_bridge.wire import units
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.signing import SigningConfig, current_signing_timestamp, load_key
from mavlink_bridge.wire.tlog import TlogWriter

logger = logging.getLogger(__name__)

DEFAULT_BASE_PORT = 15500
"""UDP port of system id 1; system id s listens on DEFAULT_BASE_PORT + s - 1."""
TLOG_FLUSH_INTERVAL_S = 0.5
"""Wall-clock seconds between tlog flushes (a crash loses at most about this much)."""


AutopilotKind = Literal["ardupilot", "px4"]
AUTOPILOT_KINDS: tuple[AutopilotKind, ...] = ("ardupilot", "px4")


class SitlConfigError(MavlinkBridgeError, ValueError):
    """A SITL runner setting is out of range."""


@dataclass(frozen=True)
class SitlConfig:
    """How the fleet is served."""

    base_port: int = DEFAULT_BASE_PORT
    """UDP port of system id 1; aircraft i listens on base_port + i (0: any free ports)."""
    tcp_base_port: int | None = None
    """TCP port of system id 1 (aircraft i: tcp_base_port + i; 0: any free ports); None:
    no TCP. Off by default: ArduPilot's 5760 is where a real SITL may already listen."""
    host: str = "127.0.0.1"
    """Address the endpoints bind."""
    speedup: float = 1.0
    """Simulated seconds per wall-clock second (math.inf: as fast as possible)."""
    step_s: float = 0.02
    """Simulated time between fleet steps and endpoint ticks, s."""
    tlog_dir: Path | None = None
    """Directory for one .tlog per aircraft (sysid<N>.tlog); None: no logs."""
    signing_key_file: Path | None = None
    """MAVLink 2 signing key (see signing.load_key); None: signing off."""
    start_mode: PlaneMode = PlaneMode.CRUISE
    """Mode every aircraft starts in."""
    start_armed: bool = True
    """Whether every aircraft starts armed (they start airborne)."""
    gcs: str | None = None
    """Ground station for the whole fleet (e.g. udpout:127.0.0.1:14550, see gcs.py); None: off."""
    adsb: AdsbConfig = field(default_factory=AdsbConfig)
    """ADS-B-in settings of every endpoint."""
    initial_stream_rate_hz: float = 0.0
    """Telemetry rate before a client asks (0: HEARTBEAT only, as ArduPlane SITL)."""
    unix_time_at_start_s: float | None = None
    """Unix time that simulated time 0 stands for; None: the wall clock at start."""
    offload_fleet_step: bool = False
    """Step the fleet in one worker thread owned by the runner, so datagrams are served
    meanwhile. Off by default: under the GIL it gains nothing unless the fleet's step
    releases it (JSBSim's does not), and it costs a thread hop per step. One thread, not
    asyncio's default executor (whose threads aborted the interpreter at loop shutdown
    after stepping JSBSim); before it ends, the fleet's optional ``release_thread()`` is
    called in it (see
    :meth:`mavlink_bridge.autopilot.fleet_vehicle.FdmFleetVehicle.release_thread`)."""

    autopilot: AutopilotKind = "ardupilot"
    """Personality of every endpoint: ardupilot (ArduPlane-like) or px4
    (:mod:`mavlink_bridge.autopilot.px4_personality`)."""
    lockstep: bool = False
    """Advance simulated time only when every guidance node has answered each step
    (:mod:`mavlink_bridge.autopilot.lockstep`); ``speedup`` is then ignored."""
    lockstep_deadline_s: float = 2.0
    """Lockstep: wall time a node may take to answer one step before it is a stall, s."""
    lockstep_connect_s: float = 8.0
    """Lockstep: wall time to wait for every node's first datagram before the first step, s
    (under the nodes' own 10 s HEARTBEAT timeout)."""
    flood_limit: FloodLimit = field(default_factory=FloodLimit)
    """Per-source token bucket of every UDP port, on the simulated clock
    (:mod:`mavlink_bridge.autopilot.peer_guard`)."""
    faults: tuple[LinkFault, ...] = ()
    """Faults injected on each aircraft's autopilot link over UDP, both directions, as the
    in-memory network injects them (the runner's ``fault_rng`` draws them). The shared
    network's faults are its relay's (mavlink_bridge.autopilot.shared_network)."""

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOT_KINDS:
            raise SitlConfigError(
                f"autopilot must be one of {list(AUTOPILOT_KINDS)}, got {self.autopilot!r}"
            )
        if not 0 <= self.base_port <= 65535:
            raise SitlConfigError(f"base_port must be 0..65535, got {self.base_port}")
        if self.tcp_base_port is not None and not 0 <= self.tcp_base_port <= 65535:
            raise SitlConfigError(f"tcp_base_port must be 0..65535, got {self.tcp_base_port}")
        if not self.speedup > 0:
            raise SitlConfigError(f"speedup must be > 0, got {self.speedup}")
        if not 0 < self.step_s <= 0.1:
            raise SitlConfigError(f"step_s must be in (0, 0.1], got {self.step_s}")


@dataclass(frozen=True)
class SitlStats:
    """What a run did."""

    sim_time_s: float
    wall_time_s: float
    steps: int
    datagrams_sent: int
    bytes_sent: int
    counters: tuple[EndpointCounters, ...]
    lockstep: LockstepStats | None = None
    """What the lockstep barrier waited for; None when free-running."""
    reason: str = "stopped"
    """Why it stopped: "duration", "condition" (``stop_when``) or "stopped" (asked to)."""
    udp: tuple[UdpCounters, ...] = ()
    """What each aircraft's UDP port refused or rate-limited, index = agent index."""
    faults: dict[str, FaultCounters] = field(default_factory=dict)
    """Fault counters by channel name ("autopilot agent 0 down"), channels with faults."""

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


def build_endpoints(
    fleet: VehicleFleet,
    config: SitlConfig,
    unix_time_at_start_s: float,
    signing: SigningConfig | None,
    rng: np.random.Generator | None,
) -> list[AutopilotEndpoint]:
    """One endpoint per aircraft of ``fleet`` (system id = index + 1), as ``config`` says.

    ``rng`` draws ADS-B noise; one child generator per aircraft is spawned from it. The
    in-memory network (:mod:`mavlink_bridge.network.memory`) builds its endpoints here too.
    """
    states = aircraft_states(fleet.state())
    envelope = fleet.envelope
    rngs: Sequence[np.random.Generator | None]
    rngs = rng.spawn(len(states)) if rng is not None else [None] * len(states)
    endpoints = []
    for index, state in enumerate(states):
        # The loiter circle the airframe can fly at its start speed, so that
        # WP_LOITER_RAD reports the circle actually flown (J3Cub: 200 m at 30 m/s).
        loiter_radius_m = max(
            EndpointConfig.loiter_radius_m,
            float(round(state.airspeed_m_s / envelope.omega_max_rad_s)),
        )
        endpoint_config = EndpointConfig(
            system_id=index + 1,
            loiter_radius_m=loiter_radius_m,
            v_min_m_s=envelope.v_min_m_s,
            v_max_m_s=envelope.v_max_m_s,
            omega_max_rad_s=envelope.omega_max_rad_s,
            bank_limit_rad=envelope.bank_limit_rad,
            start_mode=config.start_mode,
            start_armed=config.start_armed,
            adsb=config.adsb,
            initial_stream_rate_hz=config.initial_stream_rate_hz,
            unix_time_at_start_s=unix_time_at_start_s,
            signing=signing,
        )
        kind = Px4Endpoint if config.autopilot == "px4" else AutopilotEndpoint
        endpoints.append(kind(endpoint_config, state, fleet.time_s, rngs[index]))
    return endpoints


class SitlRunner:
    """Serves a fleet over MAVLink: bind with :meth:`start`, run with :meth:`run`."""

    def __init__(
        self,
        fleet: VehicleFleet,
        config: SitlConfig,
        rng: np.random.Generator | None = None,
        fault_rng: np.random.Generator | None = None,
    ) -> None:
        """``rng`` draws ADS-B noise; one child generator per aircraft is spawned from it.
        ``fault_rng`` draws ``config.faults`` (one child per channel, spawned as the
        in-memory network spawns them: :func:`mavlink_bridge.network.faults.link_channels`)."""
        self._fault_rng = fault_rng
        self.fleet = fleet
        self.config = config
        self._stop = asyncio.Event()
        self._protocols: list[EndpointProtocol] = []
        self.tcp_servers: list[EndpointTcpServer] = []
        """The TCP ports (empty unless tcp_base_port is set), index = agent index."""
        self._tlogs: list[TlogWriter] = []
        self._last_commands: list[AutopilotCommand | None] = []
        self._rng = rng
        self._steps = 0
        self._sim_start_s = fleet.time_s
        self._unix_start_s = (
            config.unix_time_at_start_s
            if config.unix_time_at_start_s is not None
            else float(math.floor(time.time()))  # a whole second: logs of two runs align
        )
        self._executor: ThreadPoolExecutor | None = None
        self._fault_channels: list[FaultChannel] = []
        self.gcs: GcsProtocol | None = None
        self._signing: SigningConfig | None = None
        if config.signing_key_file is not None:
            self._signing = SigningConfig(
                load_key(config.signing_key_file), initial_timestamp=current_signing_timestamp()
            )

    @property
    def endpoints(self) -> list[AutopilotEndpoint]:
        """The endpoints, index = agent index."""
        return [p.endpoint for p in self._protocols]

    @property
    def protocols(self) -> list[EndpointProtocol]:
        """The UDP adapters, index = agent index."""
        return list(self._protocols)

    @property
    def ports(self) -> list[int]:
        """Bound UDP port of each aircraft."""
        ports = [p.port for p in self._protocols]
        if any(port is None for port in ports):
            raise RuntimeError("SitlRunner.ports read before start() or after close()")
        return [int(port) for port in ports if port is not None]

    def connection_strings(self) -> list[str]:
        """One pymavlink/MAVProxy connection string per aircraft (MAVSDK: udpout://)."""
        return [f"udpout:{self.config.host}:{port}" for port in self.ports]

    def tcp_connection_strings(self) -> list[str]:
        """``tcp:HOST:PORT`` per aircraft (empty unless tcp_base_port is set)."""
        return [tcp.connection_string for tcp in self.tcp_servers]

    def _log_time_us(self, sim_time_s: float) -> int:
        return units.s_to_us(self._unix_start_s + sim_time_s - self._sim_start_s)

    async def start(self) -> list[str]:
        """Create the endpoints and bind their ports; returns the connection strings."""
        try:
            for index, endpoint in enumerate(
                build_endpoints(
                    self.fleet, self.config, self._unix_start_s, self._signing, self._rng
                )
            ):
                system_id = index + 1
                tlog = None
                if self.config.tlog_dir is not None:
                    tlog = TlogWriter(self.config.tlog_dir / f"sysid{system_id}.tlog")
                    self._tlogs.append(tlog)
                protocol = EndpointProtocol(
                    endpoint,
                    lambda: self.fleet.time_s,
                    self._log_time_us,
                    tlog,
                    self.config.flood_limit,
                )
                port = 0 if self.config.base_port == 0 else self.config.base_port + index
                await open_endpoint_socket(protocol, self.config.host, port)
                self._protocols.append(protocol)
                self._last_commands.append(None)
                if self.config.tcp_base_port is not None:
                    tcp = EndpointTcpServer(
                        endpoint, lambda: self.fleet.time_s, self._log_time_us, tlog, protocol
                    )
                    self.tcp_servers.append(tcp)
                    base = self.config.tcp_base_port
                    await tcp.start(self.config.host, 0 if base == 0 else base + index)
            self._attach_faults()
            if self.config.gcs is not None:
                self.gcs = await open_gcs(
                    self.config.gcs, self._protocols, lambda: self.fleet.time_s
                )
        except OSError:
            self.close()
            raise
        strings = self.connection_strings()
        for system_id, text in enumerate(strings, start=1):
            logger.info("sysid %d: %s", system_id, text)
        for system_id, tcp in enumerate(self.tcp_servers, start=1):
            logger.info("sysid %d: %s", system_id, tcp.connection_string)
        return strings

    def _attach_faults(self) -> None:
        if not self.config.faults:
            return
        rng = self._fault_rng if self._fault_rng is not None else np.random.default_rng(0)
        channels = link_channels(self.config.faults, len(self._protocols), rng)
        for index, protocol in enumerate(self._protocols):
            protocol.up, protocol.down = channels.up[index], channels.down[index]
            if self.config.lockstep:
                protocol.exempt_up = is_timesync_answer
        self._fault_channels = [c for c in channels.all() if c.active]

    def stop(self) -> None:
        """Ask :meth:`run` to return after the current step (safe from any callback)."""
        self._stop.set()

    def close(self) -> None:
        """Close sockets and tlogs, and end the fleet-step worker (idempotent)."""
        for protocol in self._protocols:
            protocol.close()
        for tcp in self.tcp_servers:
            tcp.close()
        for tlog in self._tlogs:
            tlog.close()
        if self.gcs is not None:
            self.gcs.close()
        executor, self._executor = self._executor, None
        if executor is not None:
            release = getattr(self.fleet, "release_thread", None)
            if callable(release):
                executor.submit(release).result()
            executor.shutdown(wait=True)

    def _apply_commands(self) -> None:
        now_s = self.fleet.time_s
        for index, protocol in enumerate(self._protocols):
            command = protocol.endpoint.command(now_s)
            if command != self._last_commands[index]:
                self.fleet.set_command(index, command)
                self._last_commands[index] = command

    def _release_held(self) -> None:
        now_s = self.fleet.time_s
        for protocol in self._protocols:
            protocol.release(now_s)

    def _step_once(self) -> None:
        self._release_held()
        self._apply_commands()
        self.fleet.step(self.config.step_s)
        self._publish()

    async def _step_offloaded(self, loop: asyncio.AbstractEventLoop) -> None:
        # Only this coroutine touches the fleet, so while the step runs in a worker
        # thread the loop may serve datagrams (which touch endpoints only).
        self._release_held()
        self._apply_commands()
        if self._executor is None:
            self._executor = ThreadPoolExecutor(1, thread_name_prefix="fleet-step")
        await loop.run_in_executor(self._executor, self.fleet.step, self.config.step_s)
        self._publish()

    def _publish(self) -> None:
        fleet = self.fleet
        self._steps += 1
        now_s = fleet.time_s
        states: list[VehicleState] = aircraft_states(fleet.state())
        traffic = Traffic(states)
        for index, protocol in enumerate(self._protocols):
            telemetry = protocol.endpoint.tick(now_s, states[index], traffic)
            protocol.send(telemetry, now_s)
            if self.tcp_servers:
                self.tcp_servers[index].send(telemetry, now_s)

    async def run(
        self, duration_s: float | None = None, stop_when: Callable[[float], bool] | None = None
    ) -> SitlStats:
        """Step and serve until :meth:`stop`, ``duration_s`` of simulated time, or
        ``stop_when(t)`` is true after a step (a decision on the simulated clock, so a
        lockstep run stops at the same step every time)."""
        if not self._protocols:
            await self.start()
        loop = asyncio.get_running_loop()
        lockstep = None
        if self.config.lockstep:
            lockstep = Lockstep(
                self._protocols, self.config.lockstep_deadline_s, self.config.lockstep_connect_s
            )
            await lockstep.wait_for_clients()
        wall0 = loop.time()
        sim0 = self.fleet.time_s
        last_flush = wall0
        speedup = math.inf if lockstep is not None else self.config.speedup
        reason = "stopped"
        try:
            while not self._stop.is_set():
                if duration_s is not None and self.fleet.time_s - sim0 >= duration_s - 1e-9:
                    reason = "duration"
                    break
                if self.config.offload_fleet_step:
                    await self._step_offloaded(loop)
                else:
                    self._step_once()
                if lockstep is not None:
                    await lockstep.barrier(self.fleet.time_s)
                if stop_when is not None and stop_when(self.fleet.time_s):
                    reason = "condition"
                    break
                wall = loop.time()
                if wall - last_flush >= TLOG_FLUSH_INTERVAL_S:
                    for tlog in self._tlogs:
                        tlog.flush()
                    last_flush = wall
                delay = 0.0
                if math.isfinite(speedup):
                    delay = wall0 + (self.fleet.time_s - sim0) / speedup - wall
                # Always yield, so datagrams are served even when running behind.
                await asyncio.sleep(max(0.0, delay))
        finally:
            for tlog in self._tlogs:
                tlog.flush()
        return SitlStats(
            sim_time_s=self.fleet.time_s - sim0,
            wall_time_s=loop.time() - wall0,
            steps=self._steps,
            datagrams_sent=sum(p.datagrams_sent for p in self._protocols),
            bytes_sent=sum(p.bytes_sent for p in self._protocols),
            counters=tuple(e.counters for e in self.endpoints),
            lockstep=None if lockstep is None else lockstep.stats,
            reason=reason,
            udp=tuple(p.counters for p in self._protocols),
            faults={c.name: c.counters for c in self._fault_channels},
        )


async def run_sitl(
    fleet: VehicleFleet,
    config: SitlConfig,
    rng: np.random.Generator | None = None,
    fault_rng: np.random.Generator | None = None,
    *,
    duration_s: float | None = None,
    stop_event: asyncio.Event | None = None,
    stop_when: Callable[[float], bool] | None = None,
    on_started: Callable[[list[str]], None] | None = None,
    on_tcp_started: Callable[[list[str]], None] | None = None,
) -> SitlStats:
    """Serve ``fleet`` as ``config`` says until ``stop_event`` is set, ``stop_when(t)`` says
    so after a step, or ``duration_s`` simulated seconds have passed.

    ``on_started`` receives one connection string per aircraft (index = agent index) once
    every port is bound, e.g. to print them; ``on_tcp_started`` the TCP ones (with
    ``config.tcp_base_port``), just before. Sockets and tlogs are closed on return.
    """
    runner = SitlRunner(fleet, config, rng, fault_rng)
    strings = await runner.start()
    if on_tcp_started is not None:
        on_tcp_started(runner.tcp_connection_strings())
    if on_started is not None:
        on_started(strings)
    watcher: asyncio.Task[None] | None = None
    if stop_event is not None:

        async def _watch() -> None:
            await stop_event.wait()
            runner.stop()

        watcher = asyncio.create_task(_watch())
    try:
        return await runner.run(duration_s, stop_when)
    finally:
        if watcher is not None:
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watcher
        runner.close()


def serve_sitl(
    fleet: VehicleFleet,
    config: SitlConfig,
    rng: np.random.Generator | None = None,
    fault_rng: np.random.Generator | None = None,
    *,
    duration_s: float | None = None,
    stop_when: Callable[[float], bool] | None = None,
    on_started: Callable[[list[str]], None] | None = None,
    on_tcp_started: Callable[[list[str]], None] | None = None,
) -> SitlStats:
    """Blocking form for the command line: serve until SIGINT/SIGTERM (or as run_sitl).

    ``formation sitl MISSION`` builds the fleet of the mission and calls this, printing
    the connection strings from ``on_started``. Ctrl-C stops it cleanly (tlogs flushed).
    """

    async def _main() -> SitlStats:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        try:
            return await run_sitl(
                fleet,
                config,
                rng,
                fault_rng,
                duration_s=duration_s,
                stop_event=stop,
                stop_when=stop_when,
                on_started=on_started,
                on_tcp_started=on_tcp_started,
            )
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    return asyncio.run(_main())

"""Latency of the guidance node from a telemetry packet's arrival to the command it causes,
and its CPU per UAV at 10 Hz.

Three measurements in one run, against the SITL runner serving STAND-IN aircraft
(mavlink_bridge.autopilot.standin_fleet) in a thread of this process at 1x real time, ADS-B on:

1. baseline: a minimal UDP echo process (no MAVLink, no guidance) returns every datagram;
   latency = the endpoint's send of a GLOBAL_POSITION_INT to the echo's return. This is
   the floor the sockets, the scheduler and Python set on this machine.
2. node: a real ``formation guide`` process (ardupilot profile); latency = the endpoint's
   send of the GLOBAL_POSITION_INT whose time_boot_ms a decision falls on to the arrival of
   the SET_ATTITUDE_TARGET stamped with that time_boot_ms. CPU = the process's user+system
   time over the window / the window (one UAV, 10 decisions/s, 20 Hz own telemetry,
   ADS-B from 2 neighbours at 5 Hz each).
3. node --tlog: the same with the node recording its link (.tlog).
4. in process: GuidanceLink.receive() alone on recorded datagrams (the sans-I/O core's
   compute share of the latency).

Usage: PYTHONPATH=. python benchmarks/bench_node.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "mavlink_bridge"))

from sitl_thread import SitlThread  # noqa: E402

from guidance.gain_cache import designed_gains  # noqa: E402
from guidance.mission import formation_law, load_mission  # noqa: E402
from guidance.node import GuidanceNode, NodeConfig  # noqa: E402
from mavlink_bridge.autopilot.adsb import AdsbConfig  # noqa: E402
from mavlink_bridge.autopilot.sitl import SitlConfig  # noqa: E402
from mavlink_bridge.autopilot.standin_fleet import line_abreast  # noqa: E402
from mavlink_bridge.companion.link import GuidanceLink, LinkConfig  # noqa: E402
from mavlink_bridge.companion.profiles import VehicleLimits  # noqa: E402

logger = logging.getLogger("bench_node")
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
SET_ATTITUDE_TARGET = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
ECHO = (
    "import socket,sys\n"
    "s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\n"
    "target=('127.0.0.1',int(sys.argv[1]))\n"
    "s.sendto(bytes.fromhex(sys.argv[2]),target)\n"
    "while True:\n"
    "    data,addr=s.recvfrom(4096)\n"
    "    s.sendto(data,addr)\n"
)


_ECHO_ENCODER = mavlink.MAVLink(None, 255, 0)
ECHO_HELLO = bytes(
    _ECHO_ENCODER.heartbeat_encode(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
    ).pack(_ECHO_ENCODER)
)
"""The echo's first datagram: a well-formed HEARTBEAT, the only kind of packet that makes
its sender the aircraft's client (wire.peer.PeerSelector), so that telemetry flows to it."""


def _message_id(packet: bytes) -> int:
    if packet[0] == 0xFD:
        return packet[7] | (packet[8] << 8) | (packet[9] << 16)
    return packet[5]


@dataclass
class Probe:
    """Send and arrival times (perf_counter) recorded at the endpoint."""

    sent_position: dict[int, float] = field(default_factory=dict)
    """time_boot_ms of each GLOBAL_POSITION_INT sent -> send time."""
    echoed: list[float] = field(default_factory=list)
    commands: dict[int, float] = field(default_factory=dict)
    """time_boot_ms of each SET_ATTITUDE_TARGET received -> arrival time."""
    echo_mode: bool = False
    parser: Any = field(default_factory=lambda: mavlink.MAVLink(None, 255, 0))


def _instrument(sitl: SitlThread, probe: Probe) -> None:
    protocol = sitl.runner.protocols[0]
    original_send = protocol.send
    original_receive = protocol.datagram_received

    def send(packets: Any, now_s: float) -> None:
        packets = list(packets)
        original_send(packets, now_s)
        t = time.perf_counter()
        for packet in packets:
            if _message_id(packet) == GLOBAL_POSITION_INT:
                message = probe.parser.decode(bytearray(packet))
                probe.sent_position[int(message.time_boot_ms)] = t

    def receive(data: bytes, addr: Any) -> None:
        t = time.perf_counter()
        if probe.echo_mode:
            if data[:1] == b"\xfd" and _message_id(data) == GLOBAL_POSITION_INT:
                message = probe.parser.decode(bytearray(data))
                sent = probe.sent_position.get(int(message.time_boot_ms))
                if sent is not None:
                    probe.echoed.append(t - sent)
            if data == ECHO_HELLO:
                original_receive(data, addr)
            return
        if data[:1] == b"\xfd" and _message_id(data) == SET_ATTITUDE_TARGET:
            message = probe.parser.decode(bytearray(data))
            probe.commands.setdefault(int(message.time_boot_ms), t)
        original_receive(data, addr)

    protocol.send = send  # type: ignore[method-assign]
    protocol.datagram_received = receive  # type: ignore[method-assign]


def _sitl(initial_rate_hz: float = 0.0) -> SitlThread:
    fleet = line_abreast(3, spacing_m=100.0, airspeed_m_s=26.0)
    config = SitlConfig(
        base_port=0,
        speedup=1.0,
        adsb=AdsbConfig(rate_hz=5.0),
        initial_stream_rate_hz=initial_rate_hz,
    )
    return SitlThread(fleet, config)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _percentiles_ms(samples: list[float]) -> tuple[float, float, int]:
    a = np.array(samples) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), a.size


def measure_echo(seconds: float) -> tuple[float, float, int]:
    probe = Probe(echo_mode=True)
    with _sitl(initial_rate_hz=20.0) as sitl:
        _instrument(sitl, probe)
        process = subprocess.Popen(
            [sys.executable, "-c", ECHO, str(sitl.ports[0]), ECHO_HELLO.hex()]
        )
        try:
            time.sleep(seconds)
        finally:
            process.kill()
            process.wait()
    return _percentiles_ms(probe.echoed)


def measure_node(seconds: float, tlog: Path | None) -> tuple[float, float, int, float]:
    probe = Probe()
    with _sitl() as sitl:
        _instrument(sitl, probe)
        argv = [
            sys.executable,
            "-m",
            "formation_cli.main",
            "--log-level",
            "WARNING",
            "guide",
            "--mission",
            str(MISSION),
            "--agent",
            "0",
            "--link",
            f"udpout:127.0.0.1:{sitl.ports[0]}",
        ]
        if tlog is not None:
            argv += ["--tlog", str(tlog)]
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        process = subprocess.Popen(argv, cwd=REPO, env=env)
        try:
            deadline = time.monotonic() + 30.0
            while not probe.commands and time.monotonic() < deadline:
                time.sleep(0.1)
            if not probe.commands:
                raise RuntimeError("the node sent no SET_ATTITUDE_TARGET within 30 s")
            time.sleep(2.0)  # settle (speed commands, first decisions)
            start_count = len(probe.commands)
            cpu0, wall0 = _cpu_s(process.pid), time.monotonic()
            time.sleep(seconds)
            cpu1, wall1 = _cpu_s(process.pid), time.monotonic()
        finally:
            process.send_signal(2)
            process.wait(timeout=10)
    stamps = sorted(probe.commands)[start_count:]
    latencies = [
        probe.commands[ms] - probe.sent_position[ms] for ms in stamps if ms in probe.sent_position
    ]
    p50, p99, count = _percentiles_ms(latencies)
    return p50, p99, count, (cpu1 - cpu0) / (wall1 - wall0)


def measure_in_process(seconds: float) -> tuple[float, float, int]:
    """GuidanceLink.receive() on a recorded stream: the sans-I/O compute alone."""
    from bridge_harness import make_harness

    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, REPO / ".formation-cache" / "gains"))
    harness = make_harness(3, spacing_m=100.0)
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    limits = VehicleLimits(0.6, 24.0, 38.0)
    link = GuidanceLink(LinkConfig(1, fallback_limits=limits), node, 0.0)
    endpoint = harness.endpoints[0]
    durations: list[float] = []
    from mavlink_bridge.autopilot.adsb import Traffic
    from mavlink_bridge.autopilot.vehicle import aircraft_states

    def deliver(packets: list[bytes]) -> None:
        for packet in packets:
            for reply in endpoint.receive_datagram(packet, harness.now_s):
                deliver(link.receive(reply, harness.now_s).to_autopilot)

    deliver(link.start(0.0).to_autopilot)
    for _ in range(round(seconds / harness.step_s)):
        harness.fleet.step(harness.step_s)
        states = aircraft_states(harness.fleet.state())
        traffic = Traffic(states)
        for datagram in endpoint.tick(harness.now_s, states[0], traffic):
            t0 = time.perf_counter()
            out = link.receive(datagram, harness.now_s)
            dt = time.perf_counter() - t0
            if out.decisions:
                durations.append(dt)
            deliver(out.to_autopilot)
        deliver(link.poll(harness.now_s).to_autopilot)
    return _percentiles_ms(durations)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="wall seconds per run")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    print(f"machine: {os.cpu_count()} cores; {args.seconds:.0f} s per measurement at 1x")
    p50, p99, count = measure_in_process(60.0)
    print(f"in process  GuidanceLink.receive      p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  ({count})")
    p50, p99, count = measure_echo(args.seconds)
    print(f"baseline    UDP echo process          p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  ({count})")
    p50, p99, count, cpu = measure_node(args.seconds, None)
    print(
        f"node        telemetry -> command      p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  ({count})"
        f"  CPU {100 * cpu:5.2f} % of a core per UAV at 10 Hz"
    )
    with tempfile.TemporaryDirectory() as tmp:
        p50, p99, count, cpu = measure_node(args.seconds, Path(tmp) / "guide.tlog")
    print(
        f"node --tlog telemetry -> command      p50 {p50:6.3f} ms  p99 {p99:6.3f} ms  ({count})"
        f"  CPU {100 * cpu:5.2f} % of a core per UAV at 10 Hz"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

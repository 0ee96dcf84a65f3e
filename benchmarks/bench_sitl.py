"""Real-time factor of the SITL runner: n aircraft, all streams at 10 Hz, ADS-B on.

The aircraft are the kinematic STAND-IN fleet (mavlink_bridge.standin_fleet), not JSBSim:
this measures the MAVLink side (encoding, UDP, tlogs, ADS-B) with a negligible flight
model. Each endpoint has a ground-station socket that asks for every telemetry stream at
10 Hz and is then left unread (the kernel discards what overflows its buffer), so the
sending side is measured in full without a client competing for the 2 cores. The runner
steps as fast as it can; "per aircraft" counts what each endpoint sent per simulated
second (100 telemetry + 1 HEARTBEAT + 5 ADS-B per other aircraft expected).

Usage: PYTHONPATH=. python benchmarks/bench_sitl.py [--sim-seconds 30] [--counts 1 6 10 20]
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import socket
import tempfile
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.adsb import AdsbConfig
from mavlink_bridge.sitl import SitlConfig, SitlRunner
from mavlink_bridge.standin_fleet import line_abreast
from mavlink_bridge.streams import TELEMETRY_MESSAGE_IDS

logger = logging.getLogger("bench_sitl")


async def _measure(n: int, sim_seconds: float, tlog_dir: Path) -> tuple[float, float, float]:
    fleet = line_abreast(n, spacing_m=60.0)
    config = SitlConfig(
        base_port=0,
        speedup=float("inf"),
        tlog_dir=tlog_dir,
        adsb=AdsbConfig(radius_m=5000.0, rate_hz=5.0),
    )
    runner = SitlRunner(fleet, config)
    await runner.start()
    gcs = mavlink.MAVLink(None, 255, 190)
    sinks = []
    for index, port in enumerate(runner.ports):
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", 0))
        sink.connect(("127.0.0.1", port))
        for message_id in sorted(TELEMETRY_MESSAGE_IDS):
            command = gcs.command_long_encode(index + 1, 1, 511, 0, message_id, 1e5, 0, 0, 0, 0, 0)
            sink.send(command.pack(gcs))
        sinks.append(sink)
    try:
        await runner.run(duration_s=1.0)  # the requests arrive and streams settle
        sent_before = sum(p.datagrams_sent for p in runner.protocols)
        stats = await runner.run(duration_s=sim_seconds)
        sent = sum(p.datagrams_sent for p in runner.protocols) - sent_before
    finally:
        for sink in sinks:
            sink.close()
        runner.close()
    per_aircraft = sent / n / sim_seconds
    return stats.real_time_factor, sent / stats.wall_time_s, per_aircraft


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=float, default=30.0)
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 6, 10, 20])
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.counts:
            rtf, rate, per_aircraft = asyncio.run(
                _measure(n, args.sim_seconds, Path(tmp) / f"n{n}")
            )
            rows.append((n, rtf, rate, per_aircraft))
    print("SITL runner real-time factor (STAND-IN kinematic fleet, not JSBSim)")
    print(
        "all telemetry streams at 10 Hz, ADS-B 5 Hz per target, tlogs on, "
        f"{args.sim_seconds:g} s simulated"
    )
    print(
        f"{'aircraft':>8} {'real-time factor':>17} {'datagrams/s (wall)':>19} {'per aircraft':>13}"
    )
    for n, rtf, rate, per_aircraft in rows:
        expected = 101 + 5 * (n - 1)
        print(f"{n:>8} {rtf:>16.1f}x {rate:>19.0f} {per_aircraft:>7.1f}/{expected:<5}")


if __name__ == "__main__":
    main()

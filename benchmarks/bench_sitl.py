"""Real-time factor of the SITL runner: n aircraft, all streams at 10 Hz, ADS-B on.

Two fleets, each row labelled:

- ``stand-in``: the kinematic STAND-IN (mavlink_bridge.autopilot.standin_fleet), a negligible flight
  model, so the row measures the MAVLink side alone (encoding, UDP, tlogs, ADS-B);
- ``jsbsim``: the real JSBSim fleet (``fdm.Fleet`` of J3Cub at 30 m/s, 400 m MSL, 60 m
  apart, behind :class:`mavlink_bridge.autopilot.fleet_vehicle.FdmFleetVehicle`), stepped as
  ``formation sitl`` steps it.

Each endpoint has a ground-station socket that asks for every telemetry stream at 10 Hz
and is then left unread (the kernel discards what overflows its buffer), so the sending
side is measured in full without a client competing for the 2 cores. The runner steps as
fast as it can; "per aircraft" counts what each endpoint sent per simulated second
(100 telemetry + 1 HEARTBEAT + 5 ADS-B per other aircraft expected).

Usage: PYTHONPATH=. python benchmarks/bench_sitl.py [--sim-seconds 30] [--counts 1 6 10 20]
       [--fleets stand-in jsbsim] [--repeat 1] [--step-s S] [--offload]
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import socket
import tempfile
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.autopilot.adsb import AdsbConfig
from mavlink_bridge.autopilot.sitl import SitlConfig, SitlRunner
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.autopilot.streams import TELEMETRY_MESSAGE_IDS
from mavlink_bridge.autopilot.vehicle import VehicleFleet

logger = logging.getLogger("bench_sitl")

FLEETS = ("stand-in", "jsbsim")
ORIGIN_LATITUDE_RAD = math.radians(-35.363261)
ORIGIN_LONGITUDE_RAD = math.radians(149.165230)


def jsbsim_fleet(n: int, spacing_m: float = 60.0) -> VehicleFleet:
    """n trimmed J3Cub side by side (east of each other) heading north at 30 m/s."""
    from fdm import Fleet, Pose
    from guidance.frames import ned_offset_to_geodetic_flat_rad
    from mavlink_bridge.autopilot.fleet_vehicle import FdmFleetVehicle

    poses = []
    for i in range(n):
        lat, lon = ned_offset_to_geodetic_flat_rad(
            0.0, i * spacing_m, ORIGIN_LATITUDE_RAD, ORIGIN_LONGITUDE_RAD
        )
        poses.append(Pose(float(lat), float(lon), 400.0, 0.0))
    return FdmFleetVehicle(Fleet.from_poses("J3Cub", poses, 30.0))


def make_fleet(kind: str, n: int) -> VehicleFleet:
    if kind == "stand-in":
        return line_abreast(n, spacing_m=60.0)
    return jsbsim_fleet(n)


async def _measure(
    kind: str, n: int, sim_seconds: float, tlog_dir: Path, offload: bool, step_s: float
) -> tuple[float, float, float]:
    fleet = make_fleet(kind, n)
    config = SitlConfig(
        base_port=0,
        speedup=float("inf"),
        tlog_dir=tlog_dir,
        adsb=AdsbConfig(radius_m=5000.0, rate_hz=5.0),
        offload_fleet_step=offload,
        step_s=step_s,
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
    per_aircraft = sent / n / stats.sim_time_s
    return stats.real_time_factor, sent / stats.wall_time_s, per_aircraft


def step_s(kind: str, given: float | None) -> float:
    """The fleet step of a row: as given, else what formation sitl (jsbsim) or tests use."""
    if given is not None:
        return given
    if kind == "jsbsim":
        from mavlink_bridge.autopilot.fleet_vehicle import FLEET_STEP_S

        return FLEET_STEP_S
    return SitlConfig.step_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=float, default=30.0)
    parser.add_argument("--counts", type=int, nargs="+", default=[1, 6, 10, 20])
    parser.add_argument("--fleets", nargs="+", choices=FLEETS, default=list(FLEETS))
    parser.add_argument("--repeat", type=int, default=1, help="runs per row; the best is shown")
    parser.add_argument("--offload", action="store_true", help="step the fleet in a worker thread")
    parser.add_argument(
        "--step-s",
        type=float,
        default=None,
        help="simulated time per fleet step (default: as formation sitl for jsbsim, "
        f"{SitlConfig.step_s:g} s for the stand-in)",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.fleets:
            for n in args.counts:
                best: tuple[float, float, float] | None = None
                for k in range(args.repeat):
                    result = asyncio.run(
                        _measure(
                            kind,
                            n,
                            args.sim_seconds,
                            Path(tmp) / f"{kind}-n{n}-{k}",
                            args.offload,
                            step_s(kind, args.step_s),
                        )
                    )
                    if best is None or result[0] > best[0]:
                        best = result
                assert best is not None
                rows.append((kind, n, *best))
    print("SITL runner real-time factor (fleet column: stand-in = kinematic, jsbsim = fdm.Fleet)")
    print(
        "all telemetry streams at 10 Hz, ADS-B 5 Hz per target, tlogs on, "
        f"{args.sim_seconds:g} s simulated, best of {args.repeat}, "
        f"fleet step {'in a worker thread' if args.offload else 'on the event loop'}"
    )
    print(
        f"{'fleet':>8} {'step s':>7} {'aircraft':>8} {'real-time factor':>17} "
        f"{'datagrams/s (wall)':>19} {'per aircraft':>13}"
    )
    for kind, n, rtf, rate, per_aircraft in rows:
        expected = 101 + 5 * (n - 1)
        step = step_s(kind, args.step_s)
        print(
            f"{kind:>8} {step:>7.4f} {n:>8} {rtf:>16.1f}x {rate:>19.0f} "
            f"{per_aircraft:>7.1f}/{expected:<5}"
        )


if __name__ == "__main__":
    main()

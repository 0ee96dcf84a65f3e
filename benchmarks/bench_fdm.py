"""Benchmark of the fdm package: aircraft-steps per second and real-time factor.

For 1, 10 and 20 J3Cub aircraft, compares JSBSim stepping alone with the
whole fleet (vectorised autopilot at 30 Hz, states read at each cycle,
commands written).  Run from the repository root::

    python benchmarks/bench_fdm.py [--model J3Cub] [--sim-s 20] [--repeats 3]
    python benchmarks/bench_fdm.py --tracking     # the autopilot's tracking numbers

Prints a Markdown table.  Single thread: the aircraft are stepped one after
another in this process.  Absolute numbers move by ~20 % between runs on a
shared machine; the best of ``--repeats`` runs is reported.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from fdm.aircraft import JSBSIM_RATE_HZ, Aircraft, Pose
from fdm.autopilot import AutopilotCommand
from fdm.config import CALM, WindConfig
from fdm.fleet import Fleet
from fdm.response import overshoot_fraction, settling_time_s

_log = logging.getLogger("bench_fdm")


def _poses(n: int) -> list[Pose]:
    # a line abreast, 100 m apart, at 400 m MSL
    lat0, lon0 = math.radians(30.0), math.radians(-97.0)
    metre_in_lon_rad = 1.0 / (6_378_137.0 * math.cos(lat0))
    return [Pose(lat0, lon0 + 100.0 * i * metre_in_lon_rad, 400.0, 0.0) for i in range(n)]


def bench_jsbsim_alone(model: str, n: int, sim_s: float) -> float:
    """Wall-clock seconds for ``n`` trimmed aircraft to run ``sim_s`` s with no autopilot."""
    planes = []
    for pose in _poses(n):
        plane = Aircraft(model)
        plane.initialise(pose, 30.0)
        planes.append(plane)
    steps = round(sim_s * JSBSIM_RATE_HZ)
    start = time.perf_counter()
    for plane in planes:
        plane.run(steps)
    return time.perf_counter() - start


def bench_fleet(model: str, n: int, sim_s: float) -> float:
    """Wall-clock seconds for a fleet of ``n`` with the autopilot to fly ``sim_s`` s.

    The fleet is stepped by 0.1 s (a 10 Hz guidance loop) with a turn-rate
    command changed every step and the fleet state read every step, as a
    simulator process would.
    """
    fleet = Fleet.from_poses(model, _poses(n), 30.0)
    step_s = 0.1
    start = time.perf_counter()
    k = 0
    while fleet.time_s < sim_s - 1e-9:
        omega = 0.1 * math.sin(0.05 * k)
        for i in range(n):
            fleet.set_command(i, AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=omega))
        fleet.step(step_s)
        fleet.state()
        k += 1
    return time.perf_counter() - start


def _fly(
    model: str,
    v0: float,
    schedule: Callable[[float], AutopilotCommand],
    wind: WindConfig,
    t_s: float,
) -> dict[str, np.ndarray]:
    fleet = Fleet.from_poses(model, _poses(1), v0, wind=wind)
    rows = []
    while fleet.time_s < t_s - 1e-9:
        fleet.set_command(0, schedule(fleet.time_s))
        fleet.step(1.0 / 30.0)
        s = fleet.state()
        rows.append((s.time_s, s.heading_rate_rad_s[0], s.airspeed_m_s[0], s.altitude_msl_m[0]))
    t, omega, v, h = np.asarray(rows).T
    return {"t": t, "omega": omega, "v": v, "h": h}


def tracking_table(model: str) -> str:
    """Markdown table of the autopilot's step responses (step at t = 2 s, 400 m MSL)."""
    wind5 = WindConfig(wind_north_m_s=-4.0, wind_east_m_s=3.0)
    lines = [
        "| case | wind | settling (s) | overshoot | max altitude error (m) |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for wind, wind_name in ((CALM, "calm"), (wind5, "5 m/s")):
        for v in (25.0, 30.0, 35.0):

            def turn(t: float, v: float = v) -> AutopilotCommand:
                return AutopilotCommand(v, 400.0, turn_rate_ned_rad_s=0.15 if t >= 2.0 else 0.0)

            r = _fly(model, v, turn, wind, 14.0)
            settle = settling_time_s(r["t"], r["omega"], 0.15, 0.015, 2.0)
            over = overshoot_fraction(r["t"], r["omega"], 0.0, 0.15, 2.0)
            dh = float(np.max(np.abs(r["h"] - 400.0)))
            lines.append(
                f"| turn rate 0 -> 0.15 rad/s at {v:g} m/s (10 % band) | {wind_name} "
                f"| {settle:.2f} | {over:.1%} | {dh:.2f} |"
            )
        for v0, v1 in ((25.0, 30.0), (30.0, 35.0), (35.0, 30.0), (30.0, 25.0)):

            def speed(t: float, v0: float = v0, v1: float = v1) -> AutopilotCommand:
                return AutopilotCommand(v1 if t >= 2.0 else v0, 400.0, turn_rate_ned_rad_s=0.0)

            r = _fly(model, v0, speed, wind, 22.0)
            settle = settling_time_s(r["t"], r["v"], v1, 0.5, 2.0)
            over = overshoot_fraction(r["t"], r["v"], v0, v1, 2.0)
            dh = float(np.max(np.abs(r["h"] - 400.0)))
            lines.append(
                f"| airspeed {v0:g} -> {v1:g} m/s (0.5 m/s band) | {wind_name} "
                f"| {settle:.2f} | {over:.1%} | {dh:.2f} |"
            )
        for v in (25.0, 30.0, 35.0):

            def hold(t: float, v: float = v) -> AutopilotCommand:
                return AutopilotCommand(v, 400.0, turn_rate_ned_rad_s=0.0)

            r = _fly(model, v, hold, wind, 20.0)
            dh = float(np.max(np.abs(r["h"] - 400.0)))
            lines.append(f"| straight and level at {v:g} m/s, 20 s | {wind_name} | | | {dh:.3f} |")

    for climb_m in (60.0, -60.0):

        def altitude(t: float, climb_m: float = climb_m) -> AutopilotCommand:
            return AutopilotCommand(
                24.0, 400.0 + (climb_m if t >= 2.0 else 0.0), turn_rate_ned_rad_s=0.0
            )

        r = _fly(model, 24.0, altitude, CALM, 45.0)
        settle = settling_time_s(r["t"], r["h"], 400.0 + climb_m, 1.0, 2.0)
        lines.append(
            f"| altitude {climb_m:+g} m at 24 m/s (1 m band) | calm | {settle:.2f} "
            f"| airspeed {float(np.min(r['v'])):.1f}..{float(np.max(r['v'])):.1f} m/s | |"
        )

    def bank(t: float) -> AutopilotCommand:
        return AutopilotCommand(30.0, 400.0, bank_rad=math.radians(20.0) if t >= 2.0 else 0.0)

    fleet = Fleet.from_poses(model, _poses(1), 30.0)
    rows = []
    while fleet.time_s < 12.0 - 1e-9:
        fleet.set_command(0, bank(fleet.time_s))
        fleet.step(1.0 / 30.0)
        st = fleet.state()
        rows.append((st.time_s, st.attitude_rad[0, 0], st.altitude_msl_m[0]))
    t, roll, h = np.asarray(rows).T
    settle = settling_time_s(t, roll, math.radians(20.0), math.radians(1.0), 2.0)
    over = overshoot_fraction(t, roll, 0.0, math.radians(20.0), 2.0)
    lines.append(
        f"| bank 0 -> 20 deg at 30 m/s (1 deg band) | calm | {settle:.2f} | {over:.1%} "
        f"| {float(np.max(np.abs(h - 400.0))):.2f} |"
    )
    turbulent = WindConfig(
        wind_north_m_s=5.0, turbulence_severity=3, turbulence_windspeed_20ft_m_s=7.7
    )

    def gentle_turn(t: float) -> AutopilotCommand:
        return AutopilotCommand(30.0, 400.0, turn_rate_ned_rad_s=0.1 if t >= 5.0 else 0.0)

    r = _fly(model, 30.0, gentle_turn, turbulent, 60.0)
    lines.append(
        "| 60 s at 30 m/s, 0.1 rad/s turn from t = 5 s | 5 m/s + moderate turbulence "
        f"(severity 3, 7.7 m/s at 20 ft) | | max airspeed error "
        f"{float(np.max(np.abs(r['v'] - 30.0))):.2f} m/s "
        f"| {float(np.max(np.abs(r['h'] - 400.0))):.2f} |"
    )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="J3Cub")
    parser.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (best reported)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 20])
    parser.add_argument(
        "--tracking", action="store_true", help="print the autopilot's tracking numbers instead"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.tracking:
        sys.stdout.write(tracking_table(args.model))
        return 0

    rows = []
    for n in args.sizes:
        alone = min(bench_jsbsim_alone(args.model, n, args.sim_s) for _ in range(args.repeats))
        fleet = min(bench_fleet(args.model, n, args.sim_s) for _ in range(args.repeats))
        steps = n * args.sim_s * JSBSIM_RATE_HZ
        rows.append((n, steps / alone, args.sim_s / alone, steps / fleet, args.sim_s / fleet))

    out = sys.stdout
    out.write(
        f"{args.model}, JSBSim at {JSBSIM_RATE_HZ:g} Hz, autopilot at 30 Hz, "
        f"{args.sim_s:g} s simulated, best of {args.repeats}\n\n"
    )
    out.write(
        "| aircraft | JSBSim alone: aircraft-steps/s | JSBSim alone: x real time "
        "| with autopilot: aircraft-steps/s | with autopilot: x real time |\n"
    )
    out.write("| ---: | ---: | ---: | ---: | ---: |\n")
    for n, a_sps, a_rt, f_sps, f_rt in rows:
        out.write(f"| {n} | {a_sps:,.0f} | {a_rt:,.0f} | {f_sps:,.0f} | {f_rt:,.0f} |\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

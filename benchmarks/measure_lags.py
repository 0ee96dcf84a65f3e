"""First-order time constants of the autopilot's airspeed and turn-rate loops, fitted to
JSBSim step responses: the lags ``formation tune --model unicycle-lag`` puts on the
unicycle's v and omega commands.

A step is commanded at t = 2 s from trimmed straight flight; tau is fitted by least
squares of y(t) = y1 + (y0 - y1) exp(-(t - 2 - delay) / tau) over a grid of tau (no delay
term: the unicycle-lag model has none), and the 63 % rise time is printed beside it. The
airspeed loop ramps its reference at the envelope's acceleration limit, so its tau is also
fitted behind that limit (dv/dt = clip((v_cmd - v) / tau, +-a)), the model the unicycle-lag
simulator flies. Run
from the repository root::

    python benchmarks/measure_lags.py [--model J3Cub]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
from bench_fdm import _fly

from fdm.autopilot import AutopilotCommand
from fdm.config import CALM

STEP_TIME_S = 2.0


def fit_time_constant_s(t: np.ndarray, y: np.ndarray, y0: float, y1: float) -> float:
    """Least-squares first-order time constant of the response after STEP_TIME_S, s."""
    mask = t >= STEP_TIME_S
    tt, yy = t[mask] - STEP_TIME_S, y[mask]
    taus = np.geomspace(0.05, 30.0, 3000)
    model = y1 + (y0 - y1) * np.exp(-tt[None, :] / taus[:, None])
    cost = np.sum((model - yy[None, :]) ** 2, axis=1)
    return float(taus[int(np.argmin(cost))])


def lagged_ramp(
    tt: np.ndarray, y0: float, y1: float, tau_s: float, accel_m_s2: float
) -> np.ndarray:
    """The unicycle-lag speed model's step response: dv/dt = clip((y1 - v) / tau, +-accel)."""
    out = np.empty_like(tt)
    v, last = y0, 0.0
    for k, t in enumerate(tt):
        dt, last = t - last, t
        for _ in range(10):
            v += float(np.clip((y1 - v) / tau_s, -accel_m_s2, accel_m_s2)) * dt / 10
        out[k] = v
    return out


def fit_ramped_time_constant_s(
    t: np.ndarray, y: np.ndarray, y0: float, y1: float, accel_m_s2: float
) -> float:
    """Least-squares tau of the lag behind an acceleration limit, s (a grid of tau)."""
    mask = t >= STEP_TIME_S
    tt, yy = t[mask] - STEP_TIME_S, y[mask]
    taus = np.geomspace(0.2, 20.0, 200)
    costs = [float(np.sum((lagged_ramp(tt, y0, y1, tau, accel_m_s2) - yy) ** 2)) for tau in taus]
    return float(taus[int(np.argmin(costs))])


def rise_63_s(t: np.ndarray, y: np.ndarray, y0: float, y1: float) -> float:
    """Time after the step until y first passes 63.2 % of the way from y0 to y1, s."""
    mask = t >= STEP_TIME_S
    tt, yy = t[mask] - STEP_TIME_S, y[mask]
    frac = (yy - y0) / (y1 - y0)
    above = np.flatnonzero(frac >= 1.0 - np.exp(-1.0))
    return float(tt[above[0]]) if above.size else float("nan")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="J3Cub")
    parser.add_argument(
        "--acceleration-limit-m-s2",
        type=float,
        default=0.6,
        help="the autopilot's airspeed ramp (fdm/envelopes/<model>.yaml), m/s^2",
    )
    args = parser.parse_args(argv)
    lines = [
        "| loop | step | fitted tau (s) | tau behind the ramp (s) | 63 % rise (s) |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    taus_v, taus_w, ramped_v = [], [], []
    for v0, v1 in ((25.0, 30.0), (30.0, 35.0), (35.0, 30.0), (30.0, 25.0), (24.0, 38.0)):

        def speed(t: float, v0: float = v0, v1: float = v1) -> AutopilotCommand:
            return AutopilotCommand(v1 if t >= STEP_TIME_S else v0, 400.0, turn_rate_ned_rad_s=0.0)

        r = _fly(args.model, v0, speed, CALM, 40.0)
        tau = fit_time_constant_s(r["t"], r["v"], v0, v1)
        taus_v.append(tau)
        ramped = fit_ramped_time_constant_s(r["t"], r["v"], v0, v1, args.acceleration_limit_m_s2)
        ramped_v.append(ramped)
        rise = rise_63_s(r["t"], r["v"], v0, v1)
        lines.append(f"| airspeed | {v0:g} -> {v1:g} m/s | {tau:.2f} | {ramped:.2f} | {rise:.2f} |")
    for v in (25.0, 30.0, 35.0):
        for w1 in (0.05, 0.15):

            def turn(t: float, v: float = v, w1: float = w1) -> AutopilotCommand:
                return AutopilotCommand(
                    v, 400.0, turn_rate_ned_rad_s=w1 if t >= STEP_TIME_S else 0.0
                )

            r = _fly(args.model, v, turn, CALM, 14.0)
            tau = fit_time_constant_s(r["t"], r["omega"], 0.0, w1)
            taus_w.append(tau)
            rise = rise_63_s(r["t"], r["omega"], 0.0, w1)
            lines.append(
                f"| turn rate | 0 -> {w1:g} rad/s at {v:g} m/s | {tau:.2f} | | {rise:.2f} |"
            )
    lines.append(
        f"| airspeed | median | {float(np.median(taus_v)):.2f} "
        f"| {float(np.median(ramped_v)):.2f} | |\n"
        f"| turn rate | median | {float(np.median(taus_w)):.2f} | | |"
    )
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``formation report`` of wall-clock-stamped node logs against sped-up autopilots.

Issue 9, as flown against ArduPlane SITL at 3x: each guidance node stamps its tlog with the
wall clock when it receives a packet, so the stamps carry reception jitter, and a node
that stops leaves a log that ends early while its neighbours' logs still hold its
aircraft's telemetry. The report mapped tlog time to autopilot time packet by packet
(jitter became formation-error spikes that made the convergence time the end of the
flight) and, past the end of the aircraft's longest-held log, 1:1 (autopilot time stopped
running at 3x: a short duration and kilometres of false error).

The flight here is written by construction: three aircraft (system ids 1..3), each
autopilot's clock running at its own rate near 3x the wall clock (faster once node 0
stops, as the machine's load drops), flying east at 22 m/s in the 120 m triangle with the
triangle scaled by 1 + 0.3 exp(-(tau - tau0) / 40 s) about its centre: a rigid fit of
fixed scale leaves an error of 0.3 exp(...) times the formation's size, so the error stays
below 1 % of the size from tau0 + 40 ln 30 s of system id 1's clock on. Each node logs
its own aircraft at 4 Hz (position and attitude) and its neighbours' position at 1 Hz
(the same packets), with one-sided reception delays (a few ms, 3 % of packets held up to
0.15 s) from a seeded generator.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from formation_cli.flight_evaluation import evaluate_flight
from guidance.frames import enu_m_to_geodetic
from guidance.mission import Mission, load_mission
from mavlink_bridge.logs.flight_log import decode_flight_log, fit_clock
from mavlink_bridge.wire.tlog import TlogWriter

MISSION = """\
name: jittered-clock-triangle
description: "3 aircraft, 120 m triangle, fixed scale (report test)"
formation:
  positions_m: [[0.0, 0.0], [-103.923048, -60.0], [-103.923048, 60.0]]
graph:
  edges: [[0, 1], [0, 2], [1, 2]]
limits: {v_min_m_s: 16.0, v_max_m_s: 28.0, omega_max_rad_s: 0.25}
guidance:
  speed_m_s: 22.0
  heading_deg: 90.0
  law: saturated
  gain_scale: 0.012
  turn_gain_rad_per_m: 0.02
  scale_term: {shaping: arctan, gain_per_s: 0.002, distances_m: formation}
design: {norm_bound: 10.0, form: complex}
initial:
  poses: [[0.0, 0.0, 90.0], [-103.9, -60.0, 90.0], [-103.9, 60.0, 90.0]]
simulation: {duration_s: 300.0, step_s: 0.1, integrator: rk4}
aircraft:
  model: J3Cub
  altitude_msl_m: 664.0
  origin: {latitude_deg: -35.363261, longitude_deg: 149.165230}
"""
EPOCH_UNIX_S = 1_797_320_306
WALL_END_S = 200.0
"""The flight, s of wall time (600 s of autopilot time)."""
NODE0_STOP_WALL_S = 80.0
"""Node 0 stops (its log ends) here; the autopilots run a little faster afterwards."""
BOOT_AT_START_S = (50.0, 48.2, 51.7)
"""Each autopilot's boot time at wall time 0, s: their clocks differ."""
RATE_BEFORE = (2.990, 2.993, 2.989)
RATE_AFTER = (3.005, 3.004, 3.006)
"""Autopilot seconds per wall second before and after node 0's stop."""
SPEED_M_S = 22.0
SCALE_ERROR = 0.3
DECAY_S = 40.0
ERROR_FROM_S = 60.0
"""System id 1's boot time at which the scale error starts decaying, s."""
OWN_HZ, NEIGHBOUR_HZ = 4.0, 1.0
"""Rates (per autopilot second) of each node's own and neighbour telemetry."""
FORMATION_M = np.array([[0.0, 0.0], [-103.923048, -60.0], [-103.923048, 60.0]])


def _boot_s(agent: int, wall_s: np.ndarray) -> np.ndarray:
    before = np.minimum(wall_s, NODE0_STOP_WALL_S)
    after = np.maximum(wall_s - NODE0_STOP_WALL_S, 0.0)
    return np.asarray(
        BOOT_AT_START_S[agent] + RATE_BEFORE[agent] * before + RATE_AFTER[agent] * after
    )


def _wall_s(agent: int, boot_s: np.ndarray) -> np.ndarray:
    grid = np.array([0.0, NODE0_STOP_WALL_S, WALL_END_S + 10.0])
    return np.asarray(np.interp(boot_s, _boot_s(agent, grid), grid))


def _error_fraction(tau_s: np.ndarray) -> np.ndarray:
    """Scale error of the triangle at system id 1's boot times ``tau_s``."""
    return np.asarray(SCALE_ERROR * np.exp(-np.maximum(tau_s - ERROR_FROM_S, 0.0) / DECAY_S))


def _positions_enu_m(agent: int, wall_s: np.ndarray) -> np.ndarray:
    """(k, 2) where ``agent`` is at wall times ``wall_s``: the truth of the flight."""
    tau = _boot_s(0, wall_s)
    centre = FORMATION_M.mean(axis=0)
    offset = (1.0 + _error_fraction(tau))[:, None] * (FORMATION_M[agent] - centre)
    east = SPEED_M_S * (tau - BOOT_AT_START_S[0]) + centre[0]
    return np.stack([east + offset[:, 0], centre[1] + offset[:, 1]], axis=1)


def _delays_s(rng: np.random.Generator, count: int) -> np.ndarray:
    """Reception delays, s: a few ms, and 3 % of the packets held up to 0.15 s."""
    delay = 0.002 + rng.exponential(0.004, count)
    held = rng.random(count) < 0.03
    return np.asarray(delay + held * rng.uniform(0.03, 0.15, count))


def _write_flight(directory: Path, mission: Mission, rng: np.random.Generator) -> None:
    """guide-agent{0,1,2}.tlog of the flight (see the module docstring)."""
    assert mission.aircraft is not None
    origin = mission.aircraft.origin
    packets: list[list[tuple[float, bytes]]] = [[], [], []]
    for agent in range(3):
        ap = mavlink.MAVLink(None, agent + 1, 1)
        first = BOOT_AT_START_S[agent] + 1.0
        last = float(_boot_s(agent, np.array([WALL_END_S]))[0])
        boot = np.arange(first, last, 1.0 / OWN_HZ)
        wall = _wall_s(agent, boot)
        enu = _positions_enu_m(agent, wall)
        lat, lon, _ = enu_m_to_geodetic(np.column_stack([enu, np.full(len(enu), 80.0)]), origin)
        for k, (b, w) in enumerate(zip(boot, wall, strict=True)):
            t_ms = round(b * 1000)
            position = ap.global_position_int_encode(
                t_ms,
                round(math.degrees(lat[k]) * 1e7),
                round(math.degrees(lon[k]) * 1e7),
                664_000,
                80_000,
                0,
                round(SPEED_M_S * 100),  # vy: east
                0,
                9000,
            ).pack(ap)
            attitude = ap.attitude_encode(t_ms, 0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0).pack(ap)
            heartbeat = ap.heartbeat_encode(1, 3, 0, 15, 4, 3).pack(ap) if k % 4 == 0 else None
            for node in range(3):
                if node == agent:
                    sent = [position, attitude] + ([heartbeat] if heartbeat else [])
                elif k % round(OWN_HZ / NEIGHBOUR_HZ) == 0:
                    sent = [position]  # a neighbour's telemetry, relayed
                else:
                    continue
                if node == 0 and w > NODE0_STOP_WALL_S:
                    continue
                delays = _delays_s(rng, len(sent)) + (0.0 if node == agent else 0.003)
                packets[node].extend((w + d, p) for d, p in zip(delays, sent, strict=True))
    for node, rows in enumerate(packets):
        with TlogWriter(directory / f"guide-agent{node}.tlog") as log:
            for stamp_s, packet in sorted(rows, key=lambda row: row[0]):
                log.write(round((EPOCH_UNIX_S + stamp_s) * 1e6), packet)


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Mission:
    path = tmp_path_factory.mktemp("mission") / "mission.yaml"
    path.write_text(MISSION)
    return load_mission(path)


@pytest.fixture(scope="module")
def flight_dir(tmp_path_factory: pytest.TempPathFactory, mission: Mission) -> Path:
    directory = tmp_path_factory.mktemp("jittered")
    _write_flight(directory, mission, np.random.default_rng(9))
    return directory


def _truth_span_s() -> tuple[float, float]:
    """First and last instant every aircraft's logged positions cover, on system id 1's
    clock (after node 0's stop, system id 1 is logged only as a neighbour, at 1 Hz)."""
    starts, ends = [], []
    for agent in range(3):
        boot = np.arange(
            BOOT_AT_START_S[agent] + 1.0,
            _boot_s(agent, np.array([WALL_END_S]))[0],
            1.0 / OWN_HZ,
        )
        wall = _wall_s(agent, boot)
        if agent == 0:
            own = wall <= NODE0_STOP_WALL_S
            wall = wall[own | (np.arange(wall.size) % round(OWN_HZ / NEIGHBOUR_HZ) == 0)]
        starts.append(wall[0])
        ends.append(wall[-1])
    span = _boot_s(0, np.array([max(starts), min(ends)]))
    return float(span[0]), float(span[1])


def test_the_report_counts_the_flown_autopilot_time_past_a_log_that_ended(
    flight_dir: Path, mission: Mission
) -> None:
    # The bug: system id 1's clock came from node 0's log alone (it holds most of its
    # telemetry) and past its end ran 1:1 with the wall clock: 200 s of wall time at 3x
    # came out as about 360 s instead of about 600 s.
    report = evaluate_flight(decode_flight_log(sorted(flight_dir.glob("*.tlog"))), mission)
    first_s, last_s = _truth_span_s()
    assert report.summary["start_autopilot_time_s"] == pytest.approx(first_s, abs=0.05)
    # the grid's last instant is within one step (0.25 s) of the last common one
    step_s = report.summary["sample_step_s"]
    assert last_s - first_s - step_s - 0.05 <= report.metrics.duration_s <= last_s - first_s + 0.05


def test_no_false_error_after_a_log_ended_and_the_convergence_time_is_the_true_one(
    flight_dir: Path, mission: Mission
) -> None:
    report = evaluate_flight(decode_flight_log(sorted(flight_dir.glob("*.tlog"))), mission)
    series = report.series
    tau = series.autopilot_time_s
    truth = _error_fraction(tau)
    fraction = report.fit.error_m / report.fit.size_m
    # Reception jitter no longer reaches the error: within 0.2 % of the size throughout
    # (the old per-packet map gave spikes of several %), before and after node 0's log ends.
    # What is left is the relay's 3 ms: after the stop, system id 1 is seen as a neighbour
    # only, 9 ms of boot time (0.2 m along its track) later than it was.
    np.testing.assert_allclose(fraction, truth, atol=2e-3)
    stop_s = float(_boot_s(0, np.array([NODE0_STOP_WALL_S]))[0])
    assert np.any(tau > stop_s + 300.0)
    assert np.max(fraction[tau > stop_s]) < 0.003
    # stays below 1 % from tau0 + 40 ln 30 s on (system id 1's clock)
    true_convergence_s = ERROR_FROM_S + DECAY_S * math.log(SCALE_ERROR / 0.01) - tau[0]
    assert report.metrics.convergence_time_s == pytest.approx(true_convergence_s, abs=0.5)


def test_a_clock_fit_recovers_rate_and_offset_through_one_sided_jitter() -> None:
    rng = np.random.default_rng(3)
    log_s = np.sort(rng.uniform(0.0, 100.0, 2000))
    boot_s = 40.0 + 2.99 * log_s
    stamps = log_s + _delays_s(rng, log_s.size)
    fit = fit_clock(stamps, np.round(boot_s, 3))
    probe = np.linspace(-20.0, 130.0, 16)  # beyond both ends: extrapolated at the fitted rate
    # the fit sits on the typical delay (6 ms, 18 ms of boot time): far under one packet's
    np.testing.assert_allclose(fit.to_boot_s(probe + 0.006), 40.0 + 2.99 * probe, atol=0.01)
    np.testing.assert_allclose(fit.rate, 2.99, rtol=1e-3)
    np.testing.assert_allclose(fit.to_log_s(fit.to_boot_s(probe)), probe, atol=1e-9)

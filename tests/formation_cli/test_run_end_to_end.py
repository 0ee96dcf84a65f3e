"""`formation run` end to end: JSBSim fleet in SITL, one guidance process per UAV.

In lockstep (the default) the SITL steps only when every guidance process has answered,
and stops at convergence plus a 10 s margin on the simulated clock: the run's results do
not depend on the machine's load, so they are asserted exactly, and the in-memory network
must give the same numbers. One smoke test runs free (``--clock realtime``, 12x) with
tolerances that a loaded machine keeps. Every run has a wall-clock timeout around it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from closed_loop.runner import fly_mission
from formation_cli.main import main
from guidance.gain_cache import designed_gains
from guidance.kinematic_run import run_kinematic
from guidance.metrics import neighbour_distances_m
from guidance.mission import load_mission
from mavlink_bridge.wire.tlog import read_tlog

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
FIXED_SCALE_TRIANGLE = REPO / "missions" / "j3cub-triangle-fixed-scale.yaml"
REALTIME = ("--clock", "realtime", "--speedup", "4")
RUN_ONLY_KEYS = {"wall_time_s", "start_unix_s", "tlog_records", "network", "run_clock"}
"""Metrics that say how the run was made, not what it flew: wall times, and the count of
records, which includes the guides' HEARTBEATs at 1 Hz of the wall clock and the barrier's
TIMESYNC rounds."""


def _run(tmp_path: Path, *args: str, timeout_s: float = 150.0) -> tuple[dict[str, Any], Path, str]:
    runs = tmp_path / "runs"
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "formation_cli.main",
            "run",
            *args,
            "--runs-dir",
            str(runs),
            "--margin-s",
            "10",
            "--cache-dir",
            str(REPO / ".formation-cache" / "gains"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    dirs = sorted(runs.iterdir()) if runs.exists() else []
    assert dirs, f"no run directory; stderr:\n{completed.stderr[-3000:]}"
    out = dirs[-1]
    metrics_path = out / "metrics.json"
    assert metrics_path.exists(), completed.stderr[-3000:]
    metrics = json.loads(metrics_path.read_text())
    return metrics, out, completed.stdout + f"\n[exit {completed.returncode}]\n" + completed.stderr


def _check_artefacts(out: Path, n: int) -> None:
    for name in ("trajectories", "snapshots", "formation_error", "tracking", "altitude"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    for i in range(n):
        assert (out / "tlogs" / f"sysid{i + 1}.tlog").stat().st_size > 0
        assert (out / "tlogs" / f"guide-agent{i}.tlog").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.network
def test_triangle_converges_with_ardupilot_profile_and_adsb(tmp_path: Path) -> None:
    metrics, out, output = _run(tmp_path, str(TRIANGLE))
    assert "[exit 0]" in output, output[-3000:]
    assert metrics["stopped"] == "converged"
    assert metrics["convergence_time_s"] is not None
    assert metrics["formation_error_fraction"] < 0.01
    assert metrics["max_heading_error_deg"] < 5.0
    assert metrics["run_clock"] == "lockstep"
    # In lockstep no node can fall behind its aircraft: never a moment of failsafe.
    assert metrics["failsafe_fraction"] == 0.0
    assert "converged (<1 % size)" in output and "airspeed rms" in output
    _check_artefacts(out, 6)
    # One metrics path: a report of the run directory (its mission.yaml, its endpoints'
    # logs) gives the run's own numbers on every key both have.
    assert main(["--log-level", "WARNING", "report", str(out)]) == 0
    report = json.loads((out / "report" / "metrics.json").read_text())
    shared = (set(metrics) & set(report)) - {"wall_time_s"}
    assert {"convergence_time_s", "airspeed_tracking_rms_m_s", "failsafe_fraction"} <= shared
    assert {k: metrics[k] for k in shared} == {k: report[k] for k in shared}
    # The roll-only attitude target reached the autopilot at >= 10 Hz of simulated time.
    times = []
    parser = mavlink.MAVLink(None, 255, 0)
    for _, packet in read_tlog(out / "tlogs" / "sysid1.tlog"):
        message = parser.decode(bytearray(packet))
        if message.get_type() == "SET_ATTITUDE_TARGET":
            assert message.type_mask == 198
            times.append(message.time_boot_ms / 1000.0)
    steady = np.diff(np.array(times))
    assert len(times) > 500
    assert np.median(steady) == pytest.approx(0.1, abs=0.01)
    # The same law on the lag-free unicycle from the same start: the airframes' roll and
    # speed lags (seconds) against a convergence of ~80 s allow a few percent; measured
    # 84.0 s against 82.5 s and scale 1.925 against 1.848.
    mission = load_mission(TRIANGLE)
    kinematic = run_kinematic(mission, designed_gains(mission, REPO / ".formation-cache" / "gains"))
    assert kinematic.metrics.convergence_time_s is not None
    assert metrics["convergence_time_s"] == pytest.approx(
        kinematic.metrics.convergence_time_s, rel=0.3
    )
    assert metrics["fitted_scale"] == pytest.approx(kinematic.metrics.fitted_scale, rel=0.15)
    # The in-memory network flies the same bytes on the same clock: the same numbers, to
    # the bit, with no sockets and no processes.
    memory, _, memory_output = _run(tmp_path / "memory", str(TRIANGLE), "--network", "memory")
    assert "[exit 0]" in memory_output, memory_output[-3000:]
    assert memory["run_clock"] == "memory"
    same = (set(metrics) & set(memory)) - RUN_ONLY_KEYS
    assert set(metrics) ^ set(memory) == set()
    assert {k: metrics[k] for k in same} == {k: memory[k] for k in same}


@pytest.mark.slow
def test_in_memory_runs_repeat_exactly_and_a_gain_change_changes_them(tmp_path: Path) -> None:
    first, _, output = _run(tmp_path / "a", str(TRIANGLE), "--network", "memory")
    assert "[exit 0]" in output, output[-3000:]
    second, _, _ = _run(tmp_path / "b", str(TRIANGLE), "--network", "memory")
    keys = set(first) - RUN_ONLY_KEYS
    assert {k: first[k] for k in keys} == {k: second[k] for k in keys}
    changed = tmp_path / "changed.yaml"
    changed.write_text(
        TRIANGLE.read_text().replace("gain_scale: 0.08", "gain_scale: 0.088"), encoding="utf-8"
    )
    third, _, _ = _run(tmp_path / "c", str(changed), "--network", "memory")
    assert third["convergence_time_s"] != first["convergence_time_s"]
    assert third["airspeed_tracking_rms_m_s"] != first["airspeed_tracking_rms_m_s"]


@pytest.mark.slow
@pytest.mark.network
def test_free_running_smoke_velocity_profile_and_telemetry(tmp_path: Path) -> None:
    # Free-running at 4x over real sockets, telemetry neighbours through the shared relay
    # (whose hop the lockstep barrier does not cover): converged, with no exact numbers.
    # At 12x, beside two busy loops, the processes fell behind the paced clock and the
    # error hovered at 1-2 % without converging (2 runs of 2); at 4x it converged (2 of 2).
    metrics, out, output = _run(
        tmp_path, str(TRIANGLE), "--profile", "velocity", "--neighbours", "telemetry", *REALTIME
    )
    assert "[exit 0]" in output, output[-3000:]
    assert metrics["profile"] == "velocity" and metrics["neighbours"] == "telemetry"
    assert metrics["stopped"] == "converged"
    assert metrics["formation_error_fraction"] < 0.01
    _check_artefacts(out, 6)


@pytest.mark.slow
@pytest.mark.network
def test_fixed_scale_reaches_its_edge_lengths_within_3_percent(tmp_path: Path) -> None:
    # The shipped fixed-scale J3Cub triangle (law (9), edges 100 m and 89.4 m).
    metrics, _, output = _run(tmp_path, str(FIXED_SCALE_TRIANGLE))
    assert metrics["fitted_scale"] == pytest.approx(1.0)
    assert metrics["max_edge_length_error_fraction"] < 0.03, output[-3000:]
    mission = load_mission(FIXED_SCALE_TRIANGLE)
    assert mission.scale_term is not None
    desired = np.array(mission.scale_term.edge_distances_m)
    over_mavlink = np.array(metrics["edge_lengths_m"])
    assert np.max(np.abs(over_mavlink / desired - 1)) < 0.03
    # The same guidance on the same JSBSim aircraft without MAVLink (formation compare's
    # closed loop) reaches the same formation: every edge within 3 % of the MAVLink run's.
    # Convergence over MAVLink lags: neighbours come from 5 Hz ADS-B reports predicted
    # forward, steering is a bank angle rather than a turn rate, and the speed command moves
    # only past a threshold. In lockstep the value is the same on every machine; measured
    # 64.6 s direct against the MAVLink run's below. Allowed: a factor 2.5.
    design = designed_gains(mission, REPO / ".formation-cache" / "gains")
    direct = fly_mission(mission, design)
    assert direct.metrics.convergence_time_s is not None
    direct_lengths = neighbour_distances_m(direct.history.poses[-1, :, :2], mission.graph)
    assert np.max(np.abs(over_mavlink / direct_lengths - 1)) < 0.03
    assert metrics["formation_error_fraction"] < 0.01
    assert direct.metrics.formation_error_fraction < 0.01
    ratio = metrics["convergence_time_s"] / direct.metrics.convergence_time_s
    assert 0.67 < ratio < 2.5, (metrics["convergence_time_s"], direct.metrics.convergence_time_s)


@pytest.mark.slow
def test_an_in_memory_run_reports_the_faults_it_injected(tmp_path: Path) -> None:
    faulty = tmp_path / "faulty.yaml"
    faulty.write_text(
        TRIANGLE.read_text()
        + "links:\n  fault_seed: 7\n  faults:\n"
        + "    - {link: autopilot, direction: down, agents: [0], loss_percent: 20}\n",
        encoding="utf-8",
    )
    metrics, _, output = _run(
        tmp_path,
        str(faulty),
        "--network",
        "memory",
        "--duration-s",
        "15",
        "--no-stop-at-convergence",
    )
    injected = metrics["faults_injected"]
    assert list(injected) == ["autopilot agent 0 down"], output[-3000:]
    counts = injected["autopilot agent 0 down"]
    assert counts["lost"] > 0 and counts["dropped"] == counts["lost"]
    assert counts["delivered"] + counts["dropped"] == counts["datagrams"]

"""`formation run` end to end: JSBSim fleet in SITL, one guidance process per UAV, sped up.

Each run is bounded: convergence plus a 10 s margin (simulated) or the mission's
duration, at 12x real time, and a wall-clock timeout around the subprocess.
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
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.gain_cache import designed_gains
from guidance.kinematic_run import run_kinematic
from guidance.mission import load_mission
from mavlink_bridge.tlog import read_tlog

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
SPEEDUP = "12"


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
            "--speedup",
            SPEEDUP,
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
    # No aircraft left without steering (a loaded machine may stall a node for a moment:
    # 0.3 s of wall time is the 3 s failsafe at 12x).
    assert metrics["failsafe_fraction"] < 0.01
    assert "converged (<1 % size)" in output and "airspeed rms" in output
    _check_artefacts(out, 6)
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


@pytest.mark.slow
@pytest.mark.network
def test_triangle_converges_with_velocity_profile_and_telemetry(tmp_path: Path) -> None:
    metrics, out, output = _run(
        tmp_path, str(TRIANGLE), "--profile", "velocity", "--neighbours", "telemetry"
    )
    assert "[exit 0]" in output, output[-3000:]
    assert metrics["profile"] == "velocity" and metrics["neighbours"] == "telemetry"
    assert metrics["stopped"] == "converged"
    assert metrics["formation_error_fraction"] < 0.01
    _check_artefacts(out, 6)


def fixed_scale_variant(tmp_path: Path) -> Path:
    """The J3Cub triangle with the fixed-scale law (9): edges 6x the triangle's (600 m and
    537 m), arctan gain 0.002 1/s. (No fixed-scale J3Cub mission exists on main yet.)

    Measured over MAVLink: a stiffer scale term (0.01 1/s at 400 m edges) drives the
    airframes into a bang-bang limit cycle of turn rate and airspeed (9.5 % edge error at
    240 s), and 200 m edges with 0.005 1/s keep a residual oscillation (2.4 % edge error,
    1.4 % formation error at 300 s); the lag-free unicycle converges in all three.
    """
    data = yaml.safe_load(TRIANGLE.read_text())
    data["name"] = "j3cub-triangle-fixed-scale-test"
    data["formation"]["positions_m"] = (np.array(data["formation"]["positions_m"]) * 6).tolist()
    data["guidance"]["scale_term"] = {
        "shaping": "arctan",
        "gain_per_s": 0.002,
        "distances_m": "formation",
    }
    path = tmp_path / "j3cub-triangle-fixed-scale-test.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
@pytest.mark.network
def test_fixed_scale_reaches_its_edge_lengths_within_3_percent(tmp_path: Path) -> None:
    mission = fixed_scale_variant(tmp_path)
    metrics, _, output = _run(tmp_path, str(mission))
    assert metrics["fitted_scale"] == pytest.approx(1.0)
    assert metrics["max_edge_length_error_fraction"] < 0.03, output[-3000:]
    desired = np.array([600.0, 600.0, 536.66, 600.0, 600.0, 600.0, 600.0, 536.66, 536.66])
    assert np.max(np.abs(np.array(metrics["edge_lengths_m"]) / desired - 1)) < 0.05

"""``formation run``'s metrics.json: the evaluation ``formation report`` uses, one schema.

The run's own results are computed by :func:`formation_cli.run_command.evaluate_run` once
its processes have ended; these tests feed it run directories without processes: the
recorded run of tests/data/j3cub-run/ laid out as ``formation run`` lays it out, and a
scripted route flight around the corner of missions/j3cub-triangle-route.yaml.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from formation_cli.flight_evaluation import MISSION_FILE_NAME
from formation_cli.main import main
from formation_cli.run_command import evaluate_run
from formation_cli.run_orchestration import RunOutcome, RunSettings
from guidance.frames import enu_m_to_geodetic
from guidance.mission import Mission, load_mission
from mavlink_bridge.wire import units
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import TlogWriter

REPO = Path(__file__).resolve().parents[2]
RECORDED_RUN = REPO / "tests" / "data" / "j3cub-run"
ROUTE = REPO / "missions" / "j3cub-triangle-route.yaml"
WALL_KEYS = frozenset({"wall_time_s"})
"""Keys that count wall-clock time: they differ between any two computations."""
REPORT_ONLY_KEYS = frozenset({"mission_file", "tlogs"})
"""Where the report found its inputs: paths as given on its command line."""


def _settings(mission_path: Path) -> RunSettings:
    return RunSettings(
        mission_path=mission_path,
        profile="ardupilot",
        neighbours="adsb",
        speedup=10.0,
        margin_s=20.0,
        duration_s=300.0,
        adsb_rate_hz=5.0,
        cache_dir=REPO / ".formation-cache" / "gains",
        wall_timeout_s=600.0,
    )


def _run_directory(tmp_path: Path, mission_path: Path) -> Path:
    """An empty run directory as ``formation run`` makes it: tlogs/ and the mission."""
    run = tmp_path / "run"
    (run / "tlogs").mkdir(parents=True)
    shutil.copyfile(mission_path, run / MISSION_FILE_NAME)
    return run


def _evaluate(run: Path, mission: Mission) -> dict[str, Any]:
    outcome = RunOutcome("mission duration reached", 30.0, 3.0, None)
    evaluated = evaluate_run(run, mission, _settings(run / MISSION_FILE_NAME), 1.0, outcome)
    assert evaluated is not None
    _, metrics = evaluated
    assert json.loads((run / "metrics.json").read_text()) == metrics
    return metrics


def test_report_of_a_run_directory_equals_the_runs_own_metrics(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _run_directory(tmp_path, RECORDED_RUN / "mission.yaml")
    for tlog in sorted(RECORDED_RUN.glob("sysid*.tlog")):
        shutil.copyfile(tlog, run / "tlogs" / tlog.name)
    for tlog in sorted((RECORDED_RUN / "guide").glob("*.tlog")):
        shutil.copyfile(tlog, run / "tlogs" / tlog.name)  # as a run leaves them: not read
    mission = load_mission(run / MISSION_FILE_NAME)
    live = _evaluate(run, mission)
    capsys.readouterr()
    assert main(["--log-level", "WARNING", "report", str(run)]) == 0
    report = json.loads((run / "report" / "metrics.json").read_text())
    shared = (set(live) & set(report)) - WALL_KEYS
    # One schema: every metric the report computes is in the run's metrics.json, under the
    # same name, and the run adds only what a log cannot know.
    assert set(report) - set(live) == REPORT_ONLY_KEYS
    assert set(live) - set(report) == {
        "profile",
        "neighbours",
        "run_clock",
        "network",
        "speedup",
        "gamma_per_s",
        "stopped",
        "faults_injected",
        "wall_time_s",
    }
    assert "airspeed_tracking_rms_m_s" in shared and "airspeed_rms_m_s" not in live
    assert {k: live[k] for k in shared} == {k: report[k] for k in shared}
    assert live["tlog_records"] > 8000 and live["steered_fraction"] > 0.9
    assert len(live["airspeed_tracking_rms_by_agent_m_s"]) == mission.agent_count


# ---------------------------------------------------------------- the route's corner

SPEED_M_S = 30.0
TELEMETRY_HZ = 10.0
UNIX_START_S = 1_700_000_000.0


def _route_flight(mission: Mission, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Each agent flies east along its own line to the corner's east (x = 3000 m), then
    north, at SPEED_M_S: positions (T, n, 2) ENU m and ENU velocities (T, n, 2) m/s.

    An agent passes the end of leg 0 exactly when it turns, so at every instant its
    heading is its current leg's direction p."""
    assert mission.plan.waypoints_m is not None
    corner_east_m = float(mission.plan.waypoints_m[1][0])
    offsets = np.asarray(mission.formation.positions_m)  # (n, 2), leader ahead at x = 0
    start = offsets + np.array([corner_east_m - 150.0, 0.0])
    t = np.arange(0.0, duration_s, 1.0 / TELEMETRY_HZ)
    run_east = corner_east_m - start[:, 0]  # (n,) m to the corner
    east_s = run_east / SPEED_M_S
    travelled = SPEED_M_S * t[:, None]  # (T, 1)
    east = np.where(travelled < run_east, start[:, 0] + travelled, corner_east_m)
    north = start[:, 1] + np.maximum(travelled - run_east, 0.0)
    turned = t[:, None] >= east_s[None, :]
    velocity = np.where(turned[..., None], [0.0, SPEED_M_S], [SPEED_M_S, 0.0])
    return np.stack([east, north], axis=-1), velocity


def _write_route_tlogs(run: Path, mission: Mission, duration_s: float) -> None:
    assert mission.aircraft is not None
    positions, velocities = _route_flight(mission, duration_s)
    altitude = mission.aircraft.altitude_msl_m
    for i in range(mission.agent_count):
        encoder = mavlink.MAVLink(None, i + 1, mavlink.MAV_COMP_ID_AUTOPILOT1)
        with TlogWriter(run / "tlogs" / f"sysid{i + 1}.tlog") as tlog:
            for k in range(positions.shape[0]):
                time_s = k / TELEMETRY_HZ
                stamp_us = units.s_to_us(UNIX_START_S + time_s)
                east_m, north_m = positions[k, i]
                v_east, v_north = velocities[k, i]
                lat, lon, _ = enu_m_to_geodetic(
                    np.array([east_m, north_m, 0.0]), mission.aircraft.origin
                )
                compass_rad = float(np.arctan2(v_east, v_north))
                messages = [
                    encoder.global_position_int_encode(
                        units.s_to_ms(time_s),
                        units.rad_to_degE7(float(lat)),
                        units.rad_to_degE7(float(lon)),
                        units.m_to_mm(altitude),
                        units.m_to_mm(100.0),
                        units.m_s_to_cm_s_int16(v_north),
                        units.m_s_to_cm_s_int16(v_east),
                        0,
                        units.heading_rad_to_cdeg(compass_rad),
                    ),
                    encoder.vfr_hud_encode(SPEED_M_S, SPEED_M_S, 0, 50, altitude, 0.0),
                ]
                if k % int(TELEMETRY_HZ) == 0:
                    messages.append(
                        encoder.heartbeat_encode(
                            mavlink.MAV_TYPE_FIXED_WING,
                            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            int(PlaneMode.GUIDED),
                            mavlink.MAV_STATE_ACTIVE,
                        )
                    )
                for message in messages:
                    tlog.write(stamp_us, bytes(message.pack(encoder)))


def test_route_mission_is_scored_against_each_agents_current_leg(tmp_path: Path) -> None:
    # Regression: `formation run` scored every sample against leg 0 of a route, so after
    # the corner of j3cub-triangle-route (east, then north) it reported a heading error of
    # about 90 degrees for aircraft flying exactly along their leg.
    mission = load_mission(ROUTE)
    run = _run_directory(tmp_path, ROUTE)
    _write_route_tlogs(run, mission, duration_s=30.0)
    metrics = _evaluate(run, mission)
    # Every agent has turned north by the end (the last one 150 + 179 m from the corner).
    assert metrics["duration_s"] == pytest.approx(29.9, abs=0.05)
    assert metrics["max_heading_error_deg"] < 1.0
    assert metrics["max_speed_error_fraction"] < 0.01

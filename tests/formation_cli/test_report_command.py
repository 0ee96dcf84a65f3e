"""``formation report`` over the recorded flight in tests/data/j3cub-flight/.

The report sees only the logs (and the run directory's mission.yaml); truth.json, the
flight dynamics' own state written by the recording script, is what it is checked
against.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formation_cli.flight_evaluation import (
    FlightReport,
    ReportError,
    analyse_flight,
    flight_series,
)
from formation_cli.main import main
from guidance.frames import STANDARD_GRAVITY_M_S2, enu_m_to_geodetic
from guidance.metrics import fit_formation
from guidance.mission import Mission, load_mission
from mavlink_bridge.logs.flight_log import decode_flight_log
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import TlogWriter, scan_tlog

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "j3cub-flight"
TLOGS = sorted(DATA.glob("sysid*.tlog"))
SCRIPT: dict[str, Any] = json.loads((DATA / "script.json").read_text())
TRUTH: dict[str, Any] = json.loads((DATA / "truth.json").read_text())
FIGURES = ("trajectories.png", "snapshots.png", "time_series.png", "flight.png")


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(DATA / "mission.yaml")


@pytest.fixture(scope="module")
def report(mission: Mission) -> FlightReport:
    return analyse_flight(flight_series(decode_flight_log(TLOGS), mission), mission)


def _sim_time_s(report: FlightReport) -> np.ndarray:
    return (
        report.series.log_epoch_unix_s + report.series.log_time_s - SCRIPT["unix_time_at_start_s"]
    )


def _run(argv: list[str]) -> int:
    return main(["--log-level", "WARNING", "report", *argv])


def test_report_of_a_run_directory_writes_metrics_figures_and_a_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], report: FlightReport
) -> None:
    run = tmp_path / "run"
    shutil.copytree(DATA, run)
    assert _run([str(run)]) == 0
    out = run / "report"
    metrics = json.loads((out / "metrics.json").read_text())
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000
    table = capsys.readouterr().out
    rows = ("formation error", "neighbour distance err", "turn rate vs command", str(out))
    for row in (*rows, "closest approach"):
        assert row in table
    assert metrics["mission"] == "j3cub-triangle" and metrics["agents"] == 6
    assert metrics["mission_file"] == str(run / "mission.yaml")
    assert metrics["tlog_damage"] == []
    assert metrics["tlog_records"] == sum(len(scan_tlog(p).records) for p in TLOGS)
    assert metrics["formation_error_m"] == pytest.approx(report.metrics.formation_error_m)
    assert metrics["samples"] == report.series.times_s.size > 300
    # the common span: from the last aircraft's first position report to the first's last
    log = decode_flight_log(TLOGS)
    spans = [a.clock.to_log_s(a.position.time_s[[0, -1]]) for a in log.aircraft.values()]
    common_s = min(s[1] for s in spans) - max(s[0] for s in spans)
    assert common_s - metrics["sample_step_s"] < metrics["duration_s"] <= common_s
    assert metrics["duration_s"] > 0.9 * SCRIPT["duration_s"]


def test_formation_error_matches_the_flight_dynamics(
    report: FlightReport, mission: Mission
) -> None:
    times = np.array([s["time_s"] for s in TRUTH["samples"]])
    positions = np.array([s["position_enu_m"] for s in TRUTH["samples"]])[..., :2]
    sim_s = _sim_time_s(report)
    inside = (times >= sim_s[0]) & (times <= sim_s[-1])
    assert inside.sum() > 80
    truth_fit = fit_formation(positions[inside], mission.formation, fit_scale=True)
    logged = np.interp(times[inside], sim_s, report.fit.error_m)
    # positions agree to a few cm, and the error is smooth at the 0.25 s samples
    np.testing.assert_allclose(logged, truth_fit.error_m, atol=0.2)
    np.testing.assert_allclose(
        np.interp(times[inside], sim_s, report.fit.scale), truth_fit.scale, rtol=1e-3
    )
    # The closest approach: the truth's pair, at most the truth's distance (its samples are
    # 1 s apart, the report's 0.24 s: 6.2 m against 14.3 m for agents 1 and 3).
    gaps = np.linalg.norm(positions[inside][:, :, None] - positions[inside][:, None], axis=-1)
    gaps[:, np.arange(6), np.arange(6)] = np.inf
    k, i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    assert report.summary["min_separation_pair"] == sorted([int(i), int(j)])
    assert report.summary["min_separation_m"] <= gaps[k, i, j] + 0.1
    assert report.summary["safety_distance_m"] is None


def test_metrics_are_those_of_the_sampled_flight(report: FlightReport, mission: Mission) -> None:
    s = report.summary
    edge_error = report.neighbour_distance_error_m
    assert edge_error.shape == (report.series.times_s.size, len(mission.graph.edges))
    assert s["max_neighbour_distance_error_m"] == pytest.approx(np.max(np.abs(edge_error)))
    assert s["final_max_neighbour_distance_error_m"] == pytest.approx(
        np.max(np.abs(edge_error[-1]))
    )
    times = np.array([t["time_s"] for t in TRUTH["samples"]])
    assert mission.aircraft is not None
    enu = np.array([t["position_enu_m"] for t in TRUTH["samples"]])
    _, _, altitude = enu_m_to_geodetic(enu, mission.aircraft.origin)
    sim_s = _sim_time_s(report)
    inside = (times >= sim_s[0]) & (times <= sim_s[-1])
    for agent in range(mission.agent_count):
        logged = np.interp(times[inside], sim_s, report.series.altitude_msl_m[:, agent])
        np.testing.assert_allclose(logged, altitude[inside, agent], atol=0.02)
    target = mission.aircraft.altitude_msl_m
    assert s["max_altitude_error_m"] == pytest.approx(
        np.max(np.abs(report.series.altitude_msl_m - target))
    )
    truth_max = float(np.max(np.abs(altitude[inside] - target)))
    assert truth_max - 0.02 <= s["max_altitude_error_m"] < truth_max + 0.2
    assert s["max_altitude_error_m"] < 1.0


def test_commanded_and_achieved_turn_rate_and_airspeed(report: FlightReport) -> None:
    series = report.series
    sim_s = _sim_time_s(report)
    guided = SCRIPT["guided_at_s"]
    duration = SCRIPT["duration_s"]
    mid_first_leg = guided + 0.3 * duration
    k = int(np.argmin(np.abs(sim_s - mid_first_leg)))
    # agent 0 banks 10 deg right: a clockwise turn, negative in ENU, at g tan(bank) / V
    banks = [e for e in SCRIPT["sent"] if e["sysid"] == 1 and e["kind"] == "bank"]
    (first_bank,) = {e["bank_rad"] for e in banks if e["time_s"] < mid_first_leg}
    expected = -STANDARD_GRAVITY_M_S2 * math.tan(first_bank) / series.airspeed_m_s[k, 0]
    assert series.commanded_turn_rate_enu_rad_s[k, 0] == pytest.approx(expected, rel=0.01)
    assert series.turn_rate_enu_rad_s[k, 0] == pytest.approx(expected, abs=0.004)
    assert series.commanded_bank_rad[k, 0] == pytest.approx(first_bank, abs=1e-6)
    # agent 3 flies the velocity form: -0.08 rad/s (anticlockwise), +0.08 in ENU, at 30 m/s
    assert series.commanded_turn_rate_enu_rad_s[k, 3] == pytest.approx(0.08, abs=1e-6)
    assert series.turn_rate_enu_rad_s[k, 3] == pytest.approx(0.08, abs=0.004)
    assert np.isnan(series.commanded_bank_rad[k, 3])
    assert series.commanded_airspeed_m_s[k, 3] == pytest.approx(30.0, abs=1e-4)
    # no steering before GUIDED; none 3 s after the script stopped sending
    assert np.all(np.isnan(series.commanded_turn_rate_enu_rad_s[sim_s < guided - 0.1]))
    after = sim_s > guided + duration + 3.6
    assert after.any() and np.all(np.isnan(series.commanded_turn_rate_enu_rad_s[after]))
    s = report.summary
    assert s["turn_rate_tracking_rms_rad_s"] < 0.03
    assert s["airspeed_tracking_rms_m_s"] < 1.5


def test_tlogs_with_mission_option_give_the_same_metrics(tmp_path: Path) -> None:
    assert _run([str(DATA), "--out", str(tmp_path / "a")]) == 0
    args = [*map(str, TLOGS), "--mission", str(DATA / "mission.yaml"), "--out", str(tmp_path / "b")]
    assert _run(args) == 0
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a == b


def test_missing_mission_or_aircraft_is_an_error(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.ERROR):
        assert _run([*map(str, TLOGS), "--out", str(tmp_path)]) == 2
    assert "no mission: pass --mission" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.ERROR):
        assert _run([*map(str, TLOGS[:5]), "--mission", str(DATA / "mission.yaml")]) == 2
    assert "no telemetry of system id 6" in caplog.text
    assert not (tmp_path / "metrics.json").exists()


def test_damaged_logs_are_reported_and_the_rest_is_used(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, report: FlightReport
) -> None:
    run = tmp_path / "run"
    shutil.copytree(DATA, run)
    # sysid3: cut short at 60 % inside a record, as a crash leaves it
    records3 = scan_tlog(run / "sysid3.tlog").records
    cut = records3[int(0.6 * len(records3))]
    (run / "sysid3.tlog").write_bytes((run / "sysid3.tlog").read_bytes()[: cut.offset_bytes + 20])
    # sysid2: one corrupted byte in a record a third of the way in
    records2 = scan_tlog(run / "sysid2.tlog").records
    hit = records2[len(records2) // 3]
    data = bytearray((run / "sysid2.tlog").read_bytes())
    data[hit.offset_bytes + 15] ^= 0x55
    (run / "sysid2.tlog").write_bytes(bytes(data))
    with caplog.at_level(logging.WARNING):
        assert _run([str(run)]) == 0
    damaged_at = [(run / "sysid2.tlog", hit.offset_bytes), (run / "sysid3.tlog", cut.offset_bytes)]
    for path, offset in damaged_at:
        assert f"{path}: byte {offset}:" in caplog.text
    metrics = json.loads((run / "report" / "metrics.json").read_text())
    assert [(d["file"], d["offset_bytes"]) for d in metrics["tlog_damage"]] == [
        (str(run / "sysid2.tlog"), hit.offset_bytes),
        (str(run / "sysid3.tlog"), cut.offset_bytes),
    ]
    golden_records = sum(len(scan_tlog(p).records) for p in TLOGS)
    lost = 1 + (len(records3) - int(0.6 * len(records3)))
    assert metrics["tlog_records"] == golden_records - lost
    # the readable part is used: the span ends where sysid3's log now ends, and on it the
    # formation error is the intact logs' own
    cut_sim_s = cut.timestamp_us * 1e-6 - SCRIPT["unix_time_at_start_s"]
    start_sim_s = (
        report.series.log_epoch_unix_s
        + report.series.log_time_s[0]
        - SCRIPT["unix_time_at_start_s"]
    )
    assert metrics["duration_s"] == pytest.approx(cut_sim_s - start_sim_s, abs=0.5)
    mission = load_mission(DATA / "mission.yaml")
    damaged = analyse_flight(
        flight_series(decode_flight_log(sorted(run.glob("*.tlog"))), mission), mission
    )
    n = damaged.series.times_s.size
    assert 0.5 * report.series.times_s.size < n < 0.7 * report.series.times_s.size
    np.testing.assert_allclose(damaged.fit.error_m, report.fit.error_m[:n], atol=0.05)
    # strict: exit 2, naming the first damaged file and offset
    caplog.clear()
    with caplog.at_level(logging.ERROR):
        assert _run([str(run), "--strict", "--out", str(tmp_path / "strict")]) == 2
    assert f"{run / 'sysid2.tlog'}: byte {hit.offset_bytes}:" in caplog.text


@pytest.mark.slow
@pytest.mark.network
def test_recording_script_records_a_flight_the_report_reads(tmp_path: Path) -> None:
    out = tmp_path / "flight"
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "tests" / "data" / "record_flight.py"),
            "--out",
            str(out),
            "--duration-s",
            "12",
            "--speedup",
            "4",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        check=True,
    )
    assert sorted(p.name for p in out.glob("*.tlog")) == [f"sysid{k}.tlog" for k in range(1, 7)]
    assert _run([str(out)]) == 0
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    assert metrics["tlog_damage"] == [] and metrics["agents"] == 6
    assert metrics["duration_s"] > 10.0
    assert metrics["steered_fraction"] > 0.5
    # The script steers on the simulated clock from a thread beside the runner's, so how
    # late its banks land depends on the machine (0.036-0.040 rad/s quiet or busy at
    # speedup 4 or 20, 0.053 once in CI at 20). Commands paired with the wrong aircraft,
    # sample or sign, or an autopilot that ignored them, give at least the commanded
    # rate's own rms (0.063 rad/s; 0.115 with the sign flipped).
    flown = flight_series(
        decode_flight_log(sorted(out.glob("*.tlog"))), load_mission(out / "mission.yaml")
    )
    commanded = flown.commanded_turn_rate_enu_rad_s
    commanded_rms = float(np.sqrt(np.nanmean(commanded**2)))
    assert metrics["turn_rate_tracking_rms_rad_s"] < 0.8 * commanded_rms


def test_from_guided_starts_when_the_last_aircraft_entered_guided(mission: Mission) -> None:
    log = decode_flight_log(TLOGS)
    series = flight_series(log, mission, from_mode=PlaneMode.GUIDED)
    guided = [e["time_s"] for e in SCRIPT["sent"] if e["kind"] == "mode" and e["mode"] == "GUIDED"]
    start_sim_s = series.log_epoch_unix_s + series.log_time_s[0] - SCRIPT["unix_time_at_start_s"]
    assert start_sim_s == pytest.approx(max(guided), abs=0.05)
    # nothing of the CRUISE part is left, and steering is in force from the start
    assert np.isfinite(series.commanded_turn_rate_enu_rad_s[2:]).all(axis=1)[:100].all()
    with pytest.raises(ReportError, match="never reported mode AUTO"):
        flight_series(log, mission, from_mode=PlaneMode.AUTO)


RUN_DATA = ROOT / "tests" / "data" / "j3cub-run"


def test_report_of_a_formation_run_reads_each_aircraft_once(tmp_path: Path) -> None:
    # Regression (issue 15): `formation run` leaves the endpoints' sysid<N>.tlog and the
    # guidance nodes' guide-agent<i>.tlog side by side in RUN_DIR/tlogs/, two logs of the
    # same links; the report read both and gave a maximum formation error of 877 m against
    # 142 m. The endpoints' logs are the ones read.
    run = tmp_path / "run"
    (run / "tlogs").mkdir(parents=True)
    shutil.copy(RUN_DATA / "mission.yaml", run / "mission.yaml")
    for path in sorted(RUN_DATA.glob("sysid*.tlog")) + sorted(RUN_DATA.glob("guide/*.tlog")):
        shutil.copy(path, run / "tlogs" / path.name)
    endpoints_only = tmp_path / "endpoints"
    endpoints_only.mkdir()
    shutil.copy(RUN_DATA / "mission.yaml", endpoints_only / "mission.yaml")
    for path in sorted(RUN_DATA.glob("sysid*.tlog")):
        shutil.copy(path, endpoints_only / path.name)
    assert _run([str(run)]) == 0
    assert _run([str(endpoints_only)]) == 0
    both = json.loads((run / "report" / "metrics.json").read_text())
    alone = json.loads((endpoints_only / "report" / "metrics.json").read_text())
    assert [Path(p).name for p in both["tlogs"]] == [f"sysid{k}.tlog" for k in range(1, 7)]
    for key in ("max_formation_error_m", "formation_error_m", "duration_s", "samples"):
        assert both[key] == pytest.approx(alone[key]), key


def test_report_times_are_autopilot_seconds_whatever_the_tlog_clock(tmp_path: Path) -> None:
    # Issue 9: the node stamps its tlog with the wall clock, so against an autopilot sped
    # up k times the stamps run at 1/k of time_boot_ms, and every duration and
    # convergence time came out k times short. Rewrite the recorded flight's stamps so:
    # the report must not change.
    k = 5.0
    slow = tmp_path / "slow"
    slow.mkdir()
    shutil.copy(DATA / "mission.yaml", slow / "mission.yaml")
    t0_us = min(scan_tlog(p).records[0].timestamp_us for p in TLOGS)
    for path in TLOGS:
        with TlogWriter(slow / path.name) as writer:
            for r in scan_tlog(path).records:
                writer.write(t0_us + round((r.timestamp_us - t0_us) / k), r.packet)
    assert _run([str(DATA), "--out", str(tmp_path / "original")]) == 0
    assert _run([str(slow), "--from-guided"]) == 0
    assert _run([str(DATA), "--from-guided", "--out", str(tmp_path / "guided")]) == 0
    original = json.loads((tmp_path / "original" / "metrics.json").read_text())
    guided = json.loads((tmp_path / "guided" / "metrics.json").read_text())
    rewritten = json.loads((slow / "report" / "metrics.json").read_text())
    # the span of the logs on the autopilot clock (the recorded flight's stamps are
    # simulated time, so there the two clocks agree)
    log = decode_flight_log(TLOGS)
    span_s = min(a.position.time_s[-1] for a in log.aircraft.values()) - max(
        a.position.time_s[0] for a in log.aircraft.values()
    )
    assert original["duration_s"] == pytest.approx(span_s, abs=original["sample_step_s"])
    step = guided["sample_step_s"]
    assert rewritten["sample_step_s"] == pytest.approx(step)
    assert rewritten["duration_s"] == pytest.approx(guided["duration_s"], abs=step)
    assert rewritten["samples"] == pytest.approx(guided["samples"], abs=1)
    assert rewritten["max_neighbour_distance_error_time_s"] == pytest.approx(
        guided["max_neighbour_distance_error_time_s"], abs=step
    )
    assert rewritten["start_autopilot_time_s"] == pytest.approx(
        guided["start_autopilot_time_s"], abs=0.05
    )
    assert rewritten["formation_error_m"] == pytest.approx(guided["formation_error_m"], rel=0.02)
    assert rewritten["clock"].startswith("autopilot")

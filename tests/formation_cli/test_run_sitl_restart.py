"""``formation run``'s SITL killed and started again: the guidance resumes (issue 15).

Every node used to log "mode changed ... will not re-engage" and never steer again. The
node keeps that rule; the run, which owns the simulator, restarts it and selects GUIDED on
every aircraft through the restarted SITL's ground-station port, and the nodes resume.
Real processes over UDP on 127.0.0.1 (JSBSim fleet, 6 guidance processes, sped up);
conditions polled with timeouts.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from formation_cli.guide_lines import GuideState
from formation_cli.run_orchestration import (
    Child,
    RunSettings,
    free_base_port,
    guide_argv,
    read_sitl_announcement,
    restart_sitl,
    sitl_argv,
    sitl_failed,
    start_child,
    stop_child,
    wait_for_guides,
)
from guidance.mission import load_mission
from mavlink_bridge.autopilot.endpoint import GUIDED_STEERING_TIMEOUT_S
from mavlink_bridge.logs.follower import TlogFollower
from mavlink_bridge.wire.codec import decode_packet
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import read_tlog
from tests.polling import wait_until

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def _steered_in_guided(follower: TlogFollower) -> bool:
    """Whether the aircraft of a tlog flew GUIDED with the failsafe clear (ArduPlane's 3 s
    steering timeout) at least two timeouts after GUIDED came in, which an aircraft left
    unsteered cannot show."""
    log = follower.poll()
    guided = [t for t, mode in log.custom_modes if mode == int(PlaneMode.GUIDED)]
    if not guided:
        return False
    return any(
        t >= guided[0] + 2 * GUIDED_STEERING_TIMEOUT_S
        and mode == int(PlaneMode.GUIDED)
        and not critical
        for (t, mode), (_, critical) in zip(log.custom_modes, log.failsafe, strict=True)
    )


def _unsteered_s(tlog: Path, system_id: int) -> float | None:
    """Autopilot time from the first position report of a session's tlog to the first
    attitude target its node sent (None if none came), s."""
    parser = mavlink.MAVLink(None)
    first_s = latest_s = None
    for _, packet in read_tlog(tlog):
        try:
            message = decode_packet(parser, packet)
        except mavlink.MAVError:
            continue
        if message.get_srcSystem() == system_id and message.get_type() == "GLOBAL_POSITION_INT":
            latest_s = message.time_boot_ms / 1000.0
            first_s = latest_s if first_s is None else first_s
        elif message.get_type() == "SET_ATTITUDE_TARGET" and latest_s is not None:
            assert first_s is not None
            return latest_s - first_s
    return None


@pytest.mark.slow
@pytest.mark.network
def test_a_killed_sitl_is_restarted_and_the_guidance_resumes(tmp_path: Path) -> None:
    mission = load_mission(TRIANGLE)
    n = mission.agent_count
    (tmp_path / "tlogs").mkdir()
    (tmp_path / "logs").mkdir()
    settings = RunSettings(
        mission_path=TRIANGLE,
        profile="ardupilot",
        neighbours="adsb",
        speedup=6.0,
        margin_s=0.0,
        duration_s=3000.0,
        adsb_rate_hz=5.0,
        cache_dir=CACHE,
        wall_timeout_s=600.0,
        clock="realtime",
        sitl_restarts=1,
    )
    base_port = free_base_port(n)
    expected = [f"udpout:127.0.0.1:{base_port + i}" for i in range(n)]

    def argv_for(gcs: str | None) -> list[str]:
        return sitl_argv(TRIANGLE, base_port, 6.0, tmp_path / "tlogs", 5.0, 3000.0, gcs)

    children: list[Child] = []
    try:
        guides = [
            start_child(
                f"guide {i}",
                guide_argv(
                    TRIANGLE, i, expected[i], "ardupilot", "adsb", tmp_path, CACHE, None, 120.0
                ),
                tmp_path / "logs" / f"guide{i}.log",
            )
            for i in range(n)
        ]
        children += guides
        wait_for_guides(guides, GuideState.WAITING, 90.0)
        sitl = start_child("sitl", argv_for(None), tmp_path / "logs" / "sitl.log")
        children.append(sitl)
        assert read_sitl_announcement(sitl, n, 60.0) == expected
        wait_for_guides(guides, GuideState.STEERING, 60.0)
        first = TlogFollower(tmp_path / "tlogs" / "sysid1.tlog", 1)
        wait_until(lambda: (first.poll().latest_time_s or 0.0) > 10.0, 60.0, "10 s flown")
        sitl.process.send_signal(signal.SIGKILL)
        sitl.process.wait(timeout=10)
        assert sitl_failed(sitl, guides)

        restart_sitl(settings, mission, tmp_path, argv_for, 1, expected, children)
        assert (tmp_path / "tlogs" / "sitl-session1-sysid1.tlog").stat().st_size > 0

        # Each node steers the new session: its aircraft flies GUIDED with the failsafe
        # clear (ArduPlane's 3 s steering timeout) at least 2 timeouts after GUIDED came
        # in, which an aircraft left unsteered cannot show; and it steers from its first
        # position report on. Before the fix of issue 15's restart race, a node whose
        # decision grid had run ahead on the clock it extrapolated while the SITL was down,
        # and which saw no reboot (the new clock already past the old one), stayed silent
        # until the new clock reached that grid: 11.9-12.1 s of simulated time in 2 of 3
        # runs here, its aircraft in failsafe; after it, 0.2-0.9 s (with busy cores). The
        # bound is two of ArduPlane's steering timeouts.
        followers = [
            TlogFollower(tmp_path / "tlogs" / f"sysid{i + 1}.tlog", i + 1) for i in range(n)
        ]
        for i, follower in enumerate(followers):
            wait_until(
                lambda f=follower: _steered_in_guided(f), 120.0, f"aircraft {i + 1} steered again"
            )
        unsteered = [
            _unsteered_s(tmp_path / "tlogs" / f"sysid{i + 1}.tlog", i + 1) for i in range(n)
        ]
        assert all(u is not None and u < 2 * GUIDED_STEERING_TIMEOUT_S for u in unsteered), (
            unsteered
        )
        assert all(g.process.poll() is None for g in guides)
    finally:
        for child in reversed(children):
            stop_child(child)


@pytest.mark.slow
@pytest.mark.network
def test_formation_run_restarts_its_killed_sitl_and_flies_on(tmp_path: Path) -> None:
    # The whole command: the run's own SITL is killed (SIGKILL, by its pid as the run
    # logged it); with --sitl-restarts 1 the run starts it again, selects GUIDED, and flies
    # the mission's duration on the restarted session instead of ending.
    stderr_path = tmp_path / "stderr.txt"
    argv = [
        sys.executable,
        "-m",
        "formation_cli.main",
        "run",
        str(TRIANGLE),
        "--runs-dir",
        str(tmp_path / "runs"),
        "--clock",
        "realtime",
        "--speedup",
        "8",
        "--duration-s",
        "45",
        "--no-stop-at-convergence",
        "--sitl-restarts",
        "1",
        "--cache-dir",
        str(CACHE),
    ]
    with stderr_path.open("w") as stderr:
        process = subprocess.Popen(
            argv,
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            env={**os.environ, "PYTHONPATH": str(REPO)},
        )
        try:

            def flown_s() -> float:
                times = re.findall(r"t = +(\d+\.\d) s \(wall", stderr_path.read_text())
                return float(times[-1]) if times else 0.0

            # Late enough that the restarted SITL's boot clock is behind the old one when
            # the nodes next hear it (a reboot, as they see it): up to 2 s of wall time at
            # 8x pass before a node asks a silent autopilot for its telemetry again.
            wait_until(lambda: flown_s() >= 20.0 or process.poll() is not None, 120.0, "20 s flown")
            text = stderr_path.read_text()
            match = re.search(r"started sitl \(pid (\d+)\)", text)
            assert match is not None and process.poll() is None, text[-2000:]
            os.kill(int(match.group(1)), signal.SIGKILL)
            process.communicate(timeout=180)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
    text = stderr_path.read_text()
    assert "restarting it on the same ports (1 of 1)" in text, text[-3000:]
    assert "steering mode selected on all 6 aircraft of the restarted SITL" in text
    run = next((tmp_path / "runs").iterdir())
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["stopped"] == "mission duration reached", text[-3000:]
    assert (run / "tlogs" / "sitl-session1-sysid1.tlog").stat().st_size > 0
    assert (run / "tlogs" / "sysid1.tlog").stat().st_size > 0
    for i in range(6):  # every node steered the restarted session's aircraft, at once
        assert _steered_in_guided(TlogFollower(run / "tlogs" / f"sysid{i + 1}.tlog", i + 1)), i
    unsteered = [_unsteered_s(run / "tlogs" / f"sysid{i + 1}.tlog", i + 1) for i in range(6)]
    assert all(u is not None and u < 2 * GUIDED_STEERING_TIMEOUT_S for u in unsteered), unsteered

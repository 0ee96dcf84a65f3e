"""Guidance processes dying and coming back, and neighbours going silent, over real UDP.

- A killed guidance process (SIGKILL, as a crash) leaves its aircraft without steering:
  the endpoint's GUIDED failsafe loiters it; a restarted process takes it back and the
  formation forms again (JSBSim fleet, 6 processes, sped up).
- With no ADS-B traffic in range a node flies along p at c with the formation term off
  and warns; when traffic returns the formation term comes back (stand-in fleet).
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from sitl_thread import SitlThread

from formation_cli.run_command import (
    Child,
    formation_errors,
    free_base_port,
    guide_argv,
    read_sitl_announcement,
    sitl_argv,
    snapshot_positions,
    start_child,
    stop_child,
)
from guidance.mission import load_mission
from mavlink_bridge.adsb import AdsbConfig
from mavlink_bridge.guidance_link_tlog import TlogFollower
from mavlink_bridge.modes import PlaneMode
from mavlink_bridge.sitl import SitlConfig
from mavlink_bridge.standin_fleet import line_abreast

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def _wait(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


@pytest.mark.slow
@pytest.mark.network
def test_killed_guidance_loiters_and_a_restarted_one_brings_it_back(tmp_path: Path) -> None:
    mission = load_mission(TRIANGLE)
    n = mission.agent_count
    (tmp_path / "tlogs").mkdir()
    (tmp_path / "logs").mkdir()
    children: list[Child] = []
    try:
        sitl = start_child(
            "sitl",
            sitl_argv(TRIANGLE, free_base_port(n), 12.0, tmp_path / "tlogs", 5.0, 3000.0),
            tmp_path / "logs" / "sitl.log",
            stdout_pipe=True,
        )
        children.append(sitl)
        links = read_sitl_announcement(sitl, n, timeout_s=60.0)

        def guide(i: int, tag: str = "") -> Child:
            argv = guide_argv(TRIANGLE, i, links[i], "ardupilot", "adsb", tmp_path, CACHE, None)
            return start_child(f"guide {i}", argv, tmp_path / "logs" / f"guide{i}{tag}.log")

        guides = [guide(i) for i in range(n)]
        children += guides
        followers = [
            TlogFollower(tmp_path / "tlogs" / f"sysid{i + 1}.tlog", i + 1) for i in range(n)
        ]

        def error() -> float:
            positions = snapshot_positions(mission, [f.poll() for f in followers])
            return math.inf if positions is None else formation_errors(mission, positions)[0]

        _wait(lambda: error() < 0.01, 90.0, "the formation to converge")
        victim = 2
        guides[victim].process.send_signal(signal.SIGKILL)
        guides[victim].process.wait(timeout=10)
        log = followers[victim].log

        def failsafe_now() -> bool:
            followers[victim].poll()
            return bool(log.failsafe) and log.failsafe[-1][1]

        _wait(failsafe_now, 20.0, "the endpoint's failsafe (loiter)")
        killed_at = log.failsafe[-1][0]
        assert log.custom_modes[-1][1] == int(PlaneMode.GUIDED)  # loitering within GUIDED
        # Loitering: at least a quarter turn before the new process takes over.
        _wait(
            lambda: followers[victim].poll().track[-1].time_s > killed_at + 6.0,
            20.0,
            "6 s of loiter",
        )
        restarted = guide(victim, "-restarted")
        children.append(restarted)
        _wait(lambda: not failsafe_now(), 30.0, "steering to return")
        _wait(lambda: error() < 0.01, 120.0, "the formation to form again")
        assert restarted.process.poll() is None
    finally:
        for child in reversed(children):
            stop_child(child)


@pytest.mark.slow
@pytest.mark.network
def test_no_neighbour_data_flies_along_p_at_c_then_resumes(tmp_path: Path) -> None:
    """Stand-in aircraft; ADS-B radius 0 hides the neighbours, then 3 km shows them."""
    fleet = line_abreast(3, spacing_m=100.0, airspeed_m_s=26.0)
    config = SitlConfig(base_port=0, speedup=5.0, adsb=AdsbConfig(radius_m=0.0, rate_hz=5.0))
    log_path = tmp_path / "guide.log"
    with SitlThread(fleet, config) as sitl:
        endpoint = sitl.runner.endpoints[0]
        argv = [
            sys.executable,
            "-m",
            "formation_cli.main",
            "guide",
            "--mission",
            str(TRIANGLE),
            "--agent",
            "0",
            "--link",
            f"udpout:127.0.0.1:{sitl.ports[0]}",
            "--cache-dir",
            str(CACHE),
        ]
        with log_path.open("wb") as log:
            process = subprocess.Popen(
                argv,
                cwd=REPO,
                stdout=log,
                stderr=log,
                env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"},
            )
            try:
                _wait(lambda: "formation term off" in log_path.read_text(), 30.0, "the warning")
                _wait(lambda: endpoint.mode == PlaneMode.GUIDED, 10.0, "GUIDED")

                # Along p (east, compass 90 deg) at c (30 m/s, the stand-in's AIRSPEED_MAX).
                def along_p() -> bool:
                    command = endpoint.command(sitl.runner.fleet.time_s)
                    state = sitl.runner.fleet.state()
                    heading = math.degrees(float(state.attitude_rad[0, 2])) % 360.0
                    return command.airspeed_m_s == pytest.approx(30.0) and abs(heading - 90.0) < 3.0

                _wait(along_p, 30.0, "flying east at c")
                assert not endpoint.failsafe_active
                sitl.call(lambda: endpoint.params.set("ADSB_LIST_RADIUS", 3000.0))
                _wait(lambda: "formation term on" in log_path.read_text(), 30.0, "the resume")
            finally:
                process.send_signal(signal.SIGINT)
                assert process.wait(timeout=15) == 0
    text = log_path.read_text()
    assert "flying along p at c with the formation term off" in text

"""Guidance processes dying and coming back, over real UDP.

- A killed guidance process (SIGKILL, as a crash) leaves its aircraft without steering:
  the endpoint's GUIDED failsafe loiters it; a restarted process takes it back and the
  formation forms again (JSBSim fleet, 6 processes, sped up).
"""

from __future__ import annotations

import math
import signal
from pathlib import Path

import pytest

from formation_cli.run_orchestration import (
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
from mavlink_bridge.logs.follower import TlogFollower
from mavlink_bridge.wire.modes import PlaneMode
from tests.polling import wait_until

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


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

        wait_until(lambda: error() < 0.01, 90.0, "the formation to converge")
        victim = 2
        guides[victim].process.send_signal(signal.SIGKILL)
        guides[victim].process.wait(timeout=10)
        log = followers[victim].log

        def failsafe_now() -> bool:
            followers[victim].poll()
            return bool(log.failsafe) and log.failsafe[-1][1]

        wait_until(failsafe_now, 20.0, "the endpoint's failsafe (loiter)")
        killed_at = log.failsafe[-1][0]
        assert log.custom_modes[-1][1] == int(PlaneMode.GUIDED)  # loitering within GUIDED
        # Loitering: at least a quarter turn before the new process takes over.
        wait_until(
            lambda: followers[victim].poll().track[-1].time_s > killed_at + 6.0,
            20.0,
            "6 s of loiter",
        )
        restarted = guide(victim, "-restarted")
        children.append(restarted)
        wait_until(lambda: not failsafe_now(), 30.0, "steering to return")
        wait_until(lambda: error() < 0.01, 120.0, "the formation to form again")
        assert restarted.process.poll() is None
    finally:
        for child in reversed(children):
            stop_child(child)

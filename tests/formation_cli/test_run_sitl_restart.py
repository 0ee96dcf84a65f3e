"""``formation run``'s SITL killed and started again: the guidance resumes (issue 15).

Every node used to log "mode changed ... will not re-engage" and never steer again. The
node keeps that rule; the run, which owns the simulator, restarts it and selects GUIDED on
every aircraft through the restarted SITL's ground-station port, and the nodes resume.
Real processes over UDP on 127.0.0.1 (JSBSim fleet, 6 guidance processes, sped up);
conditions polled with timeouts.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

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
from mavlink_bridge.logs.follower import TlogFollower
from mavlink_bridge.wire.modes import PlaneMode
from tests.polling import wait_until

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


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

        restarted = restart_sitl(settings, mission, tmp_path, argv_for, 1, expected)
        children.append(restarted)
        assert (tmp_path / "tlogs" / "sitl-session1-sysid1.tlog").stat().st_size > 0

        def resumed(i: int) -> bool:
            text = (tmp_path / "logs" / f"guide{i}.log").read_text(encoding="utf-8")
            return "selected again: resuming" in text

        for i in range(n):
            wait_until(lambda i=i: resumed(i), 60.0, f"guide {i} resuming")
        # The new session's aircraft fly GUIDED under steering again: the endpoint's
        # failsafe (GUIDED without steering: loiter) clears.
        followers = [
            TlogFollower(tmp_path / "tlogs" / f"sysid{i + 1}.tlog", i + 1) for i in range(n)
        ]

        def steered(follower: TlogFollower) -> bool:
            log = follower.poll()
            return bool(log.failsafe) and not log.failsafe[-1][1]

        for follower in followers:
            wait_until(lambda f=follower: steered(f), 60.0, "the failsafe cleared")
            assert follower.poll().custom_modes[-1][1] == int(PlaneMode.GUIDED)
        assert all(g.process.poll() is None for g in guides)
    finally:
        for child in reversed(children):
            stop_child(child)

"""`formation guide` and `formation run` fail clearly: no autopilot, bad link, bad mission."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def _formation(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "formation_cli.main", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )


@pytest.mark.network
def test_guide_without_an_autopilot_times_out_with_a_clear_error() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))  # a port that receives and never answers
        port = silent.getsockname()[1]
        result = _formation(
            "guide",
            "--mission",
            str(TRIANGLE),
            "--agent",
            "0",
            "--link",
            f"udpout:127.0.0.1:{port}",
            "--heartbeat-timeout-s",
            "2",
            "--cache-dir",
            str(CACHE),
        )
        data, _ = silent.recvfrom(4096)
    assert result.returncode == 3, result.stderr
    # the configured timeout is the one that fired (no wall-clock bound: the machine is shared)
    assert "no HEARTBEAT from system 1 (component 1) within 2 s" in result.stderr
    assert data[0] == 0xFD  # the node announced itself with a MAVLink 2 HEARTBEAT


@pytest.mark.parametrize(
    ("link", "message"),
    [("ftp:127.0.0.1:5760", "unsupported connection"), ("udpout:127.0.0.1:x", "not a number")],
)
def test_guide_rejects_links_it_cannot_use(link: str, message: str) -> None:
    result = _formation(
        "guide",
        "--mission",
        str(TRIANGLE),
        "--agent",
        "0",
        "--link",
        link,
        "--cache-dir",
        str(CACHE),
    )
    assert result.returncode == 2
    assert message in result.stderr


def test_guide_rejects_an_agent_outside_the_mission() -> None:
    result = _formation(
        "guide",
        "--mission",
        str(TRIANGLE),
        "--agent",
        "6",
        "--link",
        "udpout:127.0.0.1:1",
        "--cache-dir",
        str(CACHE),
    )
    assert result.returncode == 2
    assert "agents 0..5" in result.stderr


def test_run_needs_an_aircraft_section(tmp_path: Path) -> None:
    result = _formation(
        "run",
        str(REPO / "missions" / "triangle.yaml"),
        "--runs-dir",
        str(tmp_path),
        "--cache-dir",
        str(CACHE),
    )
    assert result.returncode == 2
    assert "no aircraft section" in result.stderr

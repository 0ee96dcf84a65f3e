"""`formation guide` as a real process for the tests that fly one against a stand-in SITL."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import IO, Any

REPO = Path(__file__).resolve().parents[1]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def guide_argv(port: int, *extra: str, mission: Path = TRIANGLE, agent: int = 0) -> list[str]:
    """Command line of a guide of ``mission``'s agent on ``udpout:127.0.0.1:PORT``."""
    return [
        sys.executable,
        "-m",
        "formation_cli.main",
        "guide",
        "--mission",
        str(mission),
        "--agent",
        str(agent),
        "--link",
        f"udpout:127.0.0.1:{port}",
        "--cache-dir",
        str(CACHE),
        *extra,
    ]


def start_guide(
    argv: list[str], stdout: IO[Any] | int | None, stderr: IO[Any] | int | None, **popen: Any
) -> subprocess.Popen[Any]:
    """Start ``argv`` from the repository with this checkout's packages importable."""
    return subprocess.Popen(
        argv,
        cwd=REPO,
        stdout=stdout,
        stderr=stderr,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        **popen,
    )

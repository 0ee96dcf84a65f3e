"""Ctrl-C during `formation run` ends every process it started and keeps the results."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from formation_cli.run_orchestration import sigint_default, start_child, stop_child

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def _ignores_sigint(pid: int) -> bool:
    status = Path(f"/proc/{pid}/status").read_text()
    mask = int(next(x for x in status.splitlines() if x.startswith("SigIgn:")).split()[1], 16)
    return bool(mask & (1 << (signal.SIGINT - 1)))


def test_children_are_started_with_sigint_at_its_default(tmp_path: Path) -> None:
    """The signal that stops a child (stop_child) must not be ignored there, even when the
    run itself was started with SIGINT ignored (in the background by a shell script):
    such children used to ignore it and were killed after the timeout."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert _ignores_sigint(os.getpid())
        child = start_child(
            "sleeper", [sys.executable, "-c", "import time; time.sleep(60)"], tmp_path / "log"
        )
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        assert not _ignores_sigint(child.process.pid)
    finally:
        status = stop_child(child, timeout_s=30.0)
    assert status is not None and status != -signal.SIGKILL  # stopped by the SIGINT


@pytest.mark.slow
@pytest.mark.network
def test_ctrl_c_stops_every_process_and_writes_the_run(tmp_path: Path) -> None:
    stderr_path = tmp_path / "stderr.txt"
    with stderr_path.open("w") as stderr:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "formation_cli.main",
                "run",
                str(TRIANGLE),
                "--runs-dir",
                str(tmp_path / "runs"),
                "--speedup",
                "10",
                # Long enough that the run cannot end by itself before the Ctrl-C: on busy
                # cores the lockstep run converged and stopped (exit 0) before the test,
                # starved of CPU, got to send it.
                "--duration-s",
                "100000",
                "--no-stop-at-convergence",
                "--cache-dir",
                str(REPO / ".formation-cache" / "gains"),
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            env={**os.environ, "PYTHONPATH": str(REPO)},
            # As from a terminal: a test run started in the background by a shell script
            # inherits SIGINT ignored, and Python then installs no Ctrl-C handler.
            preexec_fn=sigint_default,
        )
        try:
            # The run itself allows its guides 90 s to load, the SITL 60 s to be ready and
            # the guides 60 s to steer: on busy cores the first progress line can come late.
            deadline = time.monotonic() + 300.0
            while "formation error" not in stderr_path.read_text():
                assert time.monotonic() < deadline, stderr_path.read_text()[-2000:]
                assert process.poll() is None, stderr_path.read_text()[-2000:]
                time.sleep(0.2)
            process.send_signal(signal.SIGINT)
            stdout, _ = process.communicate(timeout=180)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
    text = stderr_path.read_text()
    assert process.returncode == 130, text[-2000:]
    pids = [int(p) for p in re.findall(r"started .+? \(pid (\d+)\)", text)]
    assert len(pids) == 7  # the SITL and six guidance processes
    assert not [pid for pid in pids if _alive(pid)]
    assert "interrupted (Ctrl-C)" in stdout
    run = next((tmp_path / "runs").iterdir())
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["stopped"] == "interrupted (Ctrl-C)"
    assert (run / "tlogs" / "sysid1.tlog").stat().st_size > 0

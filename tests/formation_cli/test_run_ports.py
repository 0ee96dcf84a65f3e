"""How ``formation run`` picks the SITL's ports and reports a SITL that dies at start."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest

from formation_cli.guide_lines import GuideState
from formation_cli.run_orchestration import (
    RunError,
    first_ephemeral_port,
    free_base_port,
    read_sitl_announcement,
    start_child,
    stop_child,
    wait_for_guides,
)


def test_the_base_port_window_is_free_and_below_the_ephemeral_range() -> None:
    # The guides and the relay bind port 0 before the SITL binds its window: a window among
    # the ephemeral ports could be taken meanwhile (it was once, and the SITL died).
    base = free_base_port(6)
    assert base + 6 <= first_ephemeral_port()
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(6)]
    try:
        for k, s in enumerate(sockets):
            s.bind(("127.0.0.1", base + k))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ephemeral:
            ephemeral.bind(("127.0.0.1", 0))
            assert ephemeral.getsockname()[1] >= first_ephemeral_port()
    finally:
        for s in sockets:
            s.close()


def test_a_sitl_that_exits_before_ready_is_reported_with_its_status_and_log(
    tmp_path: Path,
) -> None:
    code = "import sys; print('agent 0 sysid 1 udpout:127.0.0.1:1'); "
    code += "sys.stderr.write('OSError: [Errno 98] Address already in use\\n'); sys.exit(3)"
    child = start_child("sitl", [sys.executable, "-c", code], tmp_path / "sitl.log")
    try:
        with pytest.raises(RunError) as raised:
            read_sitl_announcement(child, 1, 60.0)
    finally:
        stop_child(child, 10.0)
    message = str(raised.value)
    assert message.startswith("the SITL exited with status 3 before printing 'ready'")
    assert "Address already in use" in message


def test_a_sitl_that_ends_before_a_guide_steers_ends_the_wait(tmp_path: Path) -> None:
    """A lockstep flight shorter than the guidance takes to engage (4 s at 20 % loss did
    it: the retries run on the nodes' wall clock) ended with the SITL, and the run then
    waited out the 60 s steering timeout for a guide that could no longer steer. With a
    timeout that would outlast the test's own, the wait must end with the SITL, naming it
    and the guide."""
    guide = start_child(
        "guide agent 0",
        [
            sys.executable,
            "-c",
            "import time; print('agent 0 waiting for its autopilot on x', flush=True); "
            "time.sleep(120)",
        ],
        tmp_path / "guide.log",
    )
    sitl = start_child("sitl", [sys.executable, "-c", "print('ready')"], tmp_path / "sitl.log")
    try:
        with pytest.raises(RunError) as raised:
            wait_for_guides([guide], GuideState.STEERING, 3600.0, sitl)
    finally:
        stop_child(guide, 10.0)
        stop_child(sitl, 10.0)
    message = str(raised.value)
    assert message.startswith("sitl exited with status 0 before guide agent 0 began to steer")

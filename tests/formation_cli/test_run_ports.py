"""How ``formation run`` picks the SITL's ports and reports a SITL that dies at start."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest

from formation_cli.run_orchestration import (
    RunError,
    first_ephemeral_port,
    free_base_port,
    read_sitl_announcement,
    start_child,
    stop_child,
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

"""What the SITL's tlogs stamp: the run's epoch plus simulated time (docs/logs.md).

Issue 15 found docs/logs.md promising Unix time where the SITL writes simulated time, so
that at 5x mavlogdump showed times in the future. The SITL keeps simulated time (a tlog is
then read on the autopilot's own clock, whatever the speed-up or lockstep), anchored at
the run's start epoch, and the docs now say exactly that; this pins it down.
"""

from __future__ import annotations

import socket
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_thread import SitlThread

from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.wire.tlog import read_tlog
from tests.polling import wait_until

EPOCH_S = 1_767_225_600.0
"""2026-01-01T00:00:00Z: far from the wall clock of any test run."""


def test_sitl_tlog_stamps_are_the_runs_epoch_plus_simulated_time(tmp_path: Path) -> None:
    config = SitlConfig(
        base_port=0,
        speedup=8.0,
        tlog_dir=tmp_path,
        unix_time_at_start_s=EPOCH_S,
        initial_stream_rate_hz=10.0,
    )
    gcs = mavlink.MAVLink(None, 255, 190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.bind(("127.0.0.1", 0))
        with SitlThread(line_abreast(1), config) as sitl:
            client.sendto(
                bytes(gcs.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(gcs)),
                ("127.0.0.1", sitl.ports[0]),
            )
            wait_until(lambda: sitl.runner.fleet.time_s > 3.0, 10, "3 s simulated")
    parser = mavlink.MAVLink(None)
    checked = 0
    for stamp_us, packet in read_tlog(tmp_path / "sysid1.tlog"):
        message = parser.decode(bytearray(packet))
        boot_ms = getattr(message, "time_boot_ms", None)
        if boot_ms is None or message.get_srcSystem() != 1:
            continue
        # The autopilot booted at simulated time 0, which the epoch stands for.
        assert abs(stamp_us - (EPOCH_S * 1e6 + boot_ms * 1e3)) <= 1e3
        checked += 1
    assert checked > 50

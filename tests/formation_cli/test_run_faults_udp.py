"""`formation run --network udp` honours link faults (issue 10, item 3): the SITL injects
them on both directions of each autopilot link with the in-memory network's channels and
seed scheme, and metrics.json reports them. Mirrors the in-memory test
(tests/closed_loop/test_mavlink_memory.py): every packet the faults drop is missing from
the receiver's log, and nothing else is.

Before, a UDP run warned that it flew without the mission's links.faults, and metrics.json
reported no faults injected.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from formation_cli.fault_flags import FaultFlagError, flag_fault
from formation_cli.main import main
from mavlink_bridge.wire.tlog import read_tlog

REPO = Path(__file__).resolve().parents[2]
TRIANGLE = REPO / "missions" / "j3cub-triangle.yaml"


def _packets(path: Path, system: int, component: int) -> int:
    """Packets of (system, component) in a tlog, less the lockstep barrier's TIMESYNC
    exchange, which is not faulted (mavlink_bridge/autopilot/lockstep.py): its requests
    (tc1 = 0) come from the autopilot, its answers (tc1 != 0) from the node."""
    barrier_tc1_is_zero = component == 1
    parser = mavlink.MAVLink(None)
    count = 0
    for record in read_tlog(path):
        message = parser.decode(bytearray(record[1]))
        if (message.get_srcSystem(), message.get_srcComponent()) != (system, component):
            continue
        if message.get_type() == "TIMESYNC" and (message.tc1 == 0) == barrier_tc1_is_zero:
            continue
        count += 1
    return count


@pytest.mark.slow
@pytest.mark.network
def test_a_lockstep_udp_run_drops_exactly_what_its_faults_say(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "formation_cli.main",
            "run",
            str(TRIANGLE),
            "--runs-dir",
            str(runs),
            "--cache-dir",
            str(REPO / ".formation-cache" / "gains"),
            "--duration-s",
            "4",
            "--no-stop-at-convergence",
            "--loss-pct",
            "20",
            "--fault-seed",
            "3",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    out = sorted(runs.iterdir())[-1]
    assert (out / "metrics.json").exists(), completed.stderr[-3000:]
    injected = json.loads((out / "metrics.json").read_text())["faults_injected"]
    assert sorted(injected) == sorted(
        f"autopilot agent {i} {d}" for i in range(6) for d in ("up", "down")
    )
    tlogs = out / "tlogs"
    for agent in range(6):
        system = agent + 1
        down, up = (
            injected[f"autopilot agent {agent} down"],
            injected[f"autopilot agent {agent} up"],
        )
        assert down["lost"] > 0 and down["dropped"] == down["lost"]
        # Downlink: what the endpoint sent, less what the node received, is what was lost
        # (lockstep: the node has read everything the SITL sent before it stopped).
        sent = _packets(tlogs / f"sysid{system}.tlog", system, 1)
        received = _packets(tlogs / f"guide-agent{agent}.tlog", system, 1)
        assert sent == down["datagrams"]
        assert sent - received == down["dropped"]
        # Uplink: what the endpoint recorded from its node is what the channel let through;
        # the node may have sent a few more that the SITL never read (it had stopped).
        received = _packets(tlogs / f"sysid{system}.tlog", system, 191)
        assert received == up["delivered"] == up["datagrams"] - up["dropped"]
        assert _packets(tlogs / f"guide-agent{agent}.tlog", system, 191) >= up["datagrams"]
    # A node's uplink in 4 s is a few dozen packets, and how many depends on its local
    # (wall) clock's retries while configuring: one agent may lose none at 20 %; all six
    # together never do in practice (0.8 ** 200).
    assert sum(injected[f"autopilot agent {i} up"]["lost"] for i in range(6)) > 0


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--loss-pct", "101"], "--loss-pct must be a percentage in"),
        (["--delay-ms", "-5"], "--delay-ms must be a finite number >= 0"),
        (["--corrupt-pct", "nan"], "--corrupt-pct must be a finite number"),
    ],
)
def test_fault_flags_out_of_range_are_usage_errors(
    flags: list[str], message: str, caplog: pytest.LogCaptureFixture
) -> None:
    assert main(["sitl", str(TRIANGLE), *flags]) == 2
    assert message in caplog.text


def test_fault_flags_make_one_fault_on_every_autopilot_link() -> None:
    class Args:
        loss_pct, delay_ms, jitter_ms = 10.0, 300.0, 60.0
        duplicate_pct = reorder_pct = corrupt_pct = None

    fault = flag_fault(Args())  # type: ignore[arg-type]
    assert fault is not None
    assert (fault.link, fault.direction, fault.agents) == ("autopilot", "both", None)
    assert (fault.loss_percent, fault.delay_ms, fault.jitter_ms) == (10.0, 300.0, 60.0)
    Args.loss_pct = 100.5
    with pytest.raises(FaultFlagError):
        flag_fault(Args())  # type: ignore[arg-type]

"""A junk flood at one aircraft's UDP port during `formation run` (issue 15), with the
no-flood baseline measured in the same invocation.

Each row runs ``formation run MISSION`` (lockstep over UDP by default: the SITL and one
``formation guide`` per UAV as processes). In a flood row, once the SITL has announced
agent 0's port, a second socket sends it junk datagrams at ``--rate`` per wall second for
``--flood-s`` wall seconds (or until the run ends). The table gives, per row: convergence,
the final formation error, the time in failsafe, the flooder's datagrams sent, the SITL's
count of them dropped unparsed by the per-source rate limit and of those parsed and found
invalid (logs/sitl.log's stop summary), the node traffic per simulated second (the
largest over agents, from the endpoints' tlogs: what the rate limit must leave room for),
and the lockstep stalls by agent (a node's answer not in within 2 s of wall time).

Target (issue 15): the flood leaves the formation error below 2 % and the failsafe time at
zero.

    PYTHONPATH=. nice -n 10 python benchmarks/bench_flood.py [--realtime-speedup 5]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.tlog import read_tlog

REPO = Path(__file__).resolve().parents[1]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
AGENT_LINE = re.compile(r"agent 0 sysid 1 udpout:([\d.]+):(\d+)")
STALLS = re.compile(r"lockstep: \d+ barrier rounds; stalls by agent (.*?); never")
SUMMARY = re.compile(
    r"agent 0 UDP port: (\d+) datagrams rate-limited.*?, (\d+) invalid from others"
)


@dataclass
class Row:
    name: str
    converged_s: float | None = None
    error_percent: float = float("nan")
    failsafe_s: float = float("nan")
    sent: int = 0
    rate_limited: int = 0
    invalid: int = 0
    node_rate_hz: float = float("nan")
    wall_s: float = float("nan")
    stalls: str = "-"
    exit_code: int = -1


class Flooder:
    """Sends junk datagrams at ``rate_hz`` (wall) to ``address`` for ``duration_s``."""

    def __init__(self, rate_hz: float, duration_s: float) -> None:
        self.rate_hz = rate_hz
        self.duration_s = duration_s
        self.sent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, address: tuple[str, int]) -> None:
        self._thread = threading.Thread(target=self._run, args=(address,), daemon=True)
        self._thread.start()

    def _run(self, address: tuple[str, int]) -> None:
        junk = b"\xfd\x09" + bytes(range(40))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", 0))
            start = time.monotonic()
            while not self._stop.is_set():
                elapsed = time.monotonic() - start
                if elapsed >= self.duration_s:
                    return
                due = int(elapsed * self.rate_hz) - self.sent
                for _ in range(due):
                    try:
                        sock.sendto(junk, address)
                    except OSError:
                        pass  # ICMP unreachable once the SITL has gone
                    self.sent += 1
                time.sleep(0.002)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def node_rate_hz(tlogs: Path, duration_s: float) -> float:
    """The largest number of node packets (component 191) per simulated second."""
    parser = mavlink.MAVLink(None)
    best = 0
    for path in sorted(tlogs.glob("sysid*.tlog")):
        count = 0
        for record in read_tlog(path):
            message = parser.decode(bytearray(record[1]))
            count += message.get_srcComponent() == 191
        best = max(best, count)
    return best / duration_s if duration_s > 0 else float("nan")


def fly(name: str, runs: Path, extra: list[str], flooder: Flooder | None) -> Row:
    row = Row(name)
    out_root = runs / name
    command = [
        sys.executable,
        "-m",
        "formation_cli.main",
        "--log-level",
        "INFO",
        "run",
        str(MISSION),
        "--runs-dir",
        str(out_root),
        *extra,
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    t0 = time.monotonic()
    with open(runs / f"{name}.out", "w") as log:
        proc = subprocess.Popen(command, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            if flooder is not None:
                address = None
                while address is None and proc.poll() is None:
                    for path in out_root.glob("*/logs/sitl.log"):
                        found = AGENT_LINE.search(path.read_text(errors="replace"))
                        if found:
                            address = (found.group(1), int(found.group(2)))
                    time.sleep(0.05)
                if address is not None:
                    flooder.start(address)
            row.exit_code = proc.wait(timeout=1800)
        finally:
            if flooder is not None:
                flooder.stop()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    row.wall_s = time.monotonic() - t0
    out = sorted(out_root.iterdir())[-1]
    metrics = json.loads((out / "metrics.json").read_text())
    row.converged_s = metrics["convergence_time_s"]
    row.error_percent = 100 * metrics["formation_error_fraction"]
    row.failsafe_s = metrics["failsafe_fraction"] * metrics["duration_s"]
    row.node_rate_hz = node_rate_hz(out / "tlogs", metrics["duration_s"])
    sitl_log = (out / "logs" / "sitl.log").read_text(errors="replace")
    stalls = STALLS.search(sitl_log)
    if stalls:
        row.stalls = stalls.group(1).replace(" ", "")
    if flooder is not None:
        row.sent = flooder.sent
        found = SUMMARY.search(sitl_log)
        if found:
            row.rate_limited, row.invalid = int(found.group(1)), int(found.group(2))
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=10_000.0, help="junk datagrams per wall s")
    parser.add_argument("--flood-s", type=float, default=20.0, help="wall s of flood")
    parser.add_argument(
        "--realtime-speedup",
        type=float,
        default=None,
        help="also fly both rows free-running at this speed-up (issue 15 measured at 5)",
    )
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-flood-") as tmp:
        runs = Path(tmp)
        clocks: list[tuple[str, list[str]]] = [("lockstep", [])]
        if args.realtime_speedup is not None:
            speedup = f"{args.realtime_speedup:g}"
            clocks.append((f"realtime-{speedup}x", ["--clock", "realtime", "--speedup", speedup]))
        for clock, extra in clocks:
            rows.append(fly(f"{clock}-baseline", runs, extra, None))
            rows.append(fly(f"{clock}-flood", runs, extra, Flooder(args.rate, args.flood_s)))
    print(
        f"J3Cub triangle, {MISSION.name}; flood: {args.rate:g} junk datagrams/s (wall) for "
        f"{args.flood_s:g} s at agent 0's port"
    )
    header = (
        f"{'run':<22}{'conv. s':>8}{'error %':>9}{'failsafe s':>11}{'sent':>9}"
        f"{'rate-lim.':>10}{'invalid':>9}{'node pkt/s':>11}{'wall s':>8}{'stalls':>9}"
        f"{'exit':>5}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        conv = "never" if r.converged_s is None else f"{r.converged_s:.1f}"
        print(
            f"{r.name:<22}{conv:>8}{r.error_percent:>9.3f}{r.failsafe_s:>11.2f}{r.sent:>9}"
            f"{r.rate_limited:>10}{r.invalid:>9}{r.node_rate_hz:>11.1f}{r.wall_s:>8.1f}"
            f"{r.stalls:>9}{r.exit_code:>5}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

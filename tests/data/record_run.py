"""Re-record the golden ``formation run`` in tests/data/j3cub-run/ (or anywhere with --out).

Runs ``formation run`` of the J3Cub triangle (6 aircraft, ardupilot profile, ADS-B
neighbours, free-running at speed-up 10) for --duration-s of simulated time, then keeps
what the tests need, so that tests/data/ stays under 2 MB:

- ``sysid<N>.tlog`` of every aircraft (the endpoints' logs, what ``formation report``
  reads), without their ADSB_VEHICLE records: the report never reads those and they are
  40 % of the bytes; every other record is kept byte for byte, in order;
- ``guide/guide-agent<i>.tlog`` of --guide-agents (the guidance nodes' own links, what
  ``formation replay`` reads), unchanged;
- ``metrics.json``: the live run's metrics, computed from its logs as it flew;
- ``mission.yaml``: a copy of the mission flown;
- ``gains.json``: the gains flown, which ``formation replay`` takes from beside the mission
  (designed again on another machine they can differ in the last digits).

The run is short and so does not converge (``formation run`` exits 1: expected). Usage
(from the repository root)::

    .venv/bin/python tests/data/record_run.py
    .venv/bin/python tests/data/record_run.py --out /tmp/x --duration-s 10
"""

from __future__ import annotations

import argparse
import logging
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from mavlink_bridge.wire.tlog import TlogWriter, read_tlog  # noqa: E402

logger = logging.getLogger("record_run")

MISSION = ROOT / "missions" / "j3cub-triangle.yaml"
DEFAULT_OUT = ROOT / "tests" / "data" / "j3cub-run"


def _message_id(packet: bytes) -> int:
    if packet[0] == 0xFD:
        return packet[7] | (packet[8] << 8) | (packet[9] << 16)
    return packet[5]


def copy_without(source: Path, target: Path, dropped_ids: frozenset[int]) -> int:
    """Copy a .tlog record by record, leaving out the given message ids; records kept."""
    kept = 0
    with TlogWriter(target) as writer:
        for timestamp_us, packet in read_tlog(source):
            if _message_id(packet) not in dropped_ids:
                writer.write(timestamp_us, packet)
                kept += 1
    return kept


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--duration-s", type=float, default=30.0, help="simulated s")
    parser.add_argument("--guide-agents", type=int, nargs="+", default=[0, 1])
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        argv = [
            sys.executable,
            "-m",
            "formation_cli.main",
            "run",
            str(MISSION),
            # free-running at 10x: the golden logs hold the wall-clock stamps of a real-time
            # node against a sped-up autopilot, which the report's clock fits are tested on
            "--clock",
            "realtime",
            "--speedup",
            "10",
            "--duration-s",
            f"{args.duration_s:g}",
            "--runs-dir",
            str(runs),
            "--cache-dir",
            str(ROOT / ".formation-cache" / "gains"),
        ]
        status = subprocess.run(argv, cwd=ROOT, check=False).returncode
        run_dirs = [p for p in runs.iterdir() if p.is_dir()]
        if len(run_dirs) != 1 or not (run_dirs[0] / "metrics.json").is_file():
            logger.error("formation run (exit %d) left no run directory with metrics", status)
            return 1
        run = run_dirs[0]
        if args.out.exists():
            shutil.rmtree(args.out)
        (args.out / "guide").mkdir(parents=True)
        adsb = frozenset({mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE})
        for source in sorted((run / "tlogs").glob("sysid*.tlog")):
            kept = copy_without(source, args.out / source.name, adsb)
            logger.info("%s: %d records kept", source.name, kept)
        for agent in args.guide_agents:
            name = f"guide-agent{agent}.tlog"
            shutil.copyfile(run / "tlogs" / name, args.out / "guide" / name)
        shutil.copyfile(run / "metrics.json", args.out / "metrics.json")
        shutil.copyfile(MISSION, args.out / "mission.yaml")
        shutil.copyfile(run / "gains.json", args.out / "gains.json")
    size = sum(p.stat().st_size for p in args.out.rglob("*") if p.is_file())
    logger.info("wrote %s (%d bytes)", args.out, size)
    return 0


if __name__ == "__main__":
    sys.exit(main())

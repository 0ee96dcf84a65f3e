"""GuidanceLink.receive() on a recorded node log: this tree's link against a baseline's.

The received packets of tests/data/j3cub-run/guide/guide-agent0.tlog are fed, on the log's
clock, to a fresh link of this tree and to one built from ``--baseline-ref``'s
mavlink_bridge/companion/link.py (read with ``git show``, imported beside this tree's other
modules), alternately, ``--repeats`` times each; the table gives the median time per
packet of each. It measures what a change to link.py costs on the per-packet path (the
rest of the tree is the same for both).

Usage: PYTHONPATH=. python benchmarks/bench_link_receive_ab.py [--baseline-ref main]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]
LOG = REPO / "tests" / "data" / "j3cub-run" / "guide" / "guide-agent0.tlog"
MISSION = REPO / "tests" / "data" / "j3cub-run" / "mission.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def _baseline_link(ref: str, tmp: Path) -> ModuleType:
    source = subprocess.run(
        ["git", "show", f"{ref}:mavlink_bridge/companion/link.py"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = tmp / "baseline_link.py"
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("baseline_link", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["baseline_link"] = module
    spec.loader.exec_module(module)
    return module


def _time_per_packet_us(link_module: ModuleType, records: list[tuple[float, bytes]]) -> float:
    from guidance.gain_cache import designed_gains
    from guidance.mission import formation_law, load_mission
    from guidance.node import GuidanceNode, NodeConfig

    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    config = link_module.LinkConfig(target_system=1)
    link = link_module.GuidanceLink(config, node, records[0][0])
    link.start(records[0][0])
    start = time.perf_counter()
    for local_s, packet in records:
        link.receive(packet, local_s)
    return (time.perf_counter() - start) / len(records) * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-ref", default="main")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    from mavlink_bridge.companion import link as current
    from mavlink_bridge.companion.link import COMPANION_COMPONENT_ID
    from mavlink_bridge.wire import units
    from mavlink_bridge.wire.tlog import scan_tlog

    records = [
        (units.us_to_s(r.timestamp_us), r.packet)
        for r in scan_tlog(LOG).records
        if not (r.packet[0] == 0xFD and r.packet[6] == COMPANION_COMPONENT_ID)
    ]
    with tempfile.TemporaryDirectory() as tmp:
        baseline = _baseline_link(args.baseline_ref, Path(tmp))
        times: dict[str, list[float]] = {"baseline": [], "this tree": []}
        for _ in range(args.repeats):
            times["baseline"].append(_time_per_packet_us(baseline, records))
            times["this tree"].append(_time_per_packet_us(current, records))
    print(
        f"GuidanceLink.receive, {len(records)} received packets of {LOG.name}, "
        f"median of {args.repeats}"
    )
    print(f"{'link.py':<28} {'us/packet':>10}")
    for name, samples in times.items():
        label = f"{name} ({args.baseline_ref})" if name == "baseline" else name
        print(f"{label:<28} {statistics.median(samples):>10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

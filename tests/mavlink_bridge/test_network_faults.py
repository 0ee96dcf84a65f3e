"""Fault injection with netem's meanings, seeded: what each fault does to a stream.

Statistical checks use enough datagrams that the expected value lies far inside the
binomial band asserted (5 standard deviations), and a fixed seed, so they are exact
repeats run after run.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.errors import MissionError
from guidance.mission import BurstLoss, LinkFault, load_mission
from mavlink_bridge.network.faults import FaultChannel, FaultConfigError, channel
from tests.conftest import MISSIONS_DIR

N = 20_000


def heartbeat(seq: int) -> bytes:
    mav = mavlink.MAVLink(None, 1, 1)
    mav.seq = seq % 256
    return bytes(mav.heartbeat_encode(1, 3, 0, 0, 0).pack(mav))


def adsb() -> bytes:
    mav = mavlink.MAVLink(None, 1, 1)
    msg = mav.adsb_vehicle_encode(1, 0, 0, 0, 0, 0, 0, 0, b"A", 14, 0, 0, 0)
    return bytes(msg.pack(mav))


def feed(ch: FaultChannel, n: int = N, step_s: float = 0.01) -> list[list[tuple[float, bytes]]]:
    return [ch.send(heartbeat(k), k * step_s) for k in range(n)]


def within(count: int, n: int, p: float) -> bool:
    sigma = math.sqrt(n * p * (1 - p))
    return abs(count - n * p) <= 5 * sigma + 1


def test_independent_loss_rate_and_reproducibility() -> None:
    fault = LinkFault("autopilot", loss_percent=30.0)
    a = FaultChannel("a", [fault], np.random.default_rng(7))
    b = FaultChannel("b", [fault], np.random.default_rng(7))
    c = FaultChannel("c", [fault], np.random.default_rng(8))
    out_a, out_b, out_c = feed(a), feed(b), feed(c)
    assert out_a == out_b
    assert out_a != out_c
    assert a.counters.lost == sum(1 for o in out_a if not o)
    assert within(a.counters.lost, N, 0.30)
    assert a.counters.delivered + a.counters.dropped == N


def test_cut_windows_drop_everything_inside_and_nothing_outside() -> None:
    ch = FaultChannel(
        "a", [LinkFault("autopilot", cuts_s=((10.0, 20.0), (50.0, 51.0)))], np.random.default_rng(0)
    )
    for k in range(10_000):
        t = k * 0.01
        out = ch.send(heartbeat(k), t)
        inside = 10.0 <= t < 20.0 or 50.0 <= t < 51.0
        assert (out == []) == inside, t
    assert ch.counters.cut == 1000 + 100


def test_gilbert_elliott_gives_the_stationary_loss_in_bursts() -> None:
    burst = BurstLoss(enter_bad_percent=2.0, leave_bad_percent=20.0)
    ch = FaultChannel("a", [LinkFault("autopilot", burst=burst)], np.random.default_rng(3))
    lost = [not o for o in feed(ch, n=100_000)]
    # Stationary share of the bad state: p / (p + r); every packet in it is lost.
    assert sum(lost) / len(lost) == pytest.approx(0.02 / 0.22, rel=0.1)
    runs, run = [], 0
    for x in lost:
        if x:
            run += 1
        elif run:
            runs.append(run)
            run = 0
    # Burst lengths are geometric with mean 1 / r = 5, far above independent loss's ~1.1.
    assert np.mean(runs) == pytest.approx(5.0, rel=0.15)


def test_delay_with_jitter_stays_in_its_band_and_reorders() -> None:
    ch = FaultChannel(
        "a", [LinkFault("autopilot", delay_ms=300.0, jitter_ms=60.0)], np.random.default_rng(1)
    )
    out = feed(ch, n=2000)
    arrivals = [o[0][0] for o in out]
    for k, t in enumerate(arrivals):
        assert 0.24 - 1e-12 <= t - k * 0.01 <= 0.36 + 1e-12
    assert any(later < earlier for earlier, later in itertools.pairwise(arrivals))
    assert ch.counters.delayed == 2000


def test_reorder_sends_a_share_at_once_past_the_delay() -> None:
    ch = FaultChannel(
        "a",
        [LinkFault("autopilot", delay_ms=100.0, reorder_percent=25.0)],
        np.random.default_rng(2),
    )
    out = feed(ch)
    at_once = sum(1 for k, o in enumerate(out) if o[0][0] == pytest.approx(k * 0.01))
    assert at_once == ch.counters.reordered
    assert within(at_once, N, 0.25)


def test_duplication_and_corruption() -> None:
    fault = LinkFault("autopilot", duplicate_percent=10.0, corrupt_percent=5.0)
    ch = FaultChannel("a", [fault], np.random.default_rng(4))
    originals = [heartbeat(k) for k in range(N)]
    outs = [ch.send(d, k * 0.01) for k, d in enumerate(originals)]
    assert sum(len(o) for o in outs) == N + ch.counters.duplicated
    assert within(ch.counters.duplicated, N, 0.10)
    assert within(ch.counters.corrupted, N, 0.05)
    flipped = 0
    for original, out in zip(originals, outs, strict=True):
        for _, data in out:
            diff = int.from_bytes(original, "big") ^ int.from_bytes(data, "big")
            assert diff == 0 or diff.bit_count() == 1
            flipped += diff != 0
    # A corrupted datagram that is also duplicated carries the same flip in both copies.
    assert flipped >= ch.counters.corrupted


def test_a_message_filter_touches_only_those_messages() -> None:
    fault = LinkFault("autopilot", messages=("ADSB_VEHICLE",), loss_percent=100.0)
    ch = FaultChannel("a", [fault], np.random.default_rng(0))
    assert ch.send(adsb(), 0.0) == []
    assert ch.send(heartbeat(0), 0.0) == [(0.0, heartbeat(0))]
    assert ch.send(b"", 0.0) == [(0.0, b"")]


def test_unknown_message_names_are_refused() -> None:
    with pytest.raises(FaultConfigError, match="NOT_A_MESSAGE"):
        FaultChannel(
            "a", [LinkFault("autopilot", messages=("NOT_A_MESSAGE",))], np.random.default_rng(0)
        )


def test_channels_pick_the_faults_of_their_link_direction_and_agent() -> None:
    faults = (
        LinkFault("autopilot", direction="up", agents=(1,), loss_percent=50.0),
        LinkFault("autopilot", direction="both", delay_ms=10.0),
        LinkFault("shared", loss_percent=10.0),
    )
    rng = np.random.default_rng(0)
    assert len(channel(faults, "autopilot", "up", 1, rng).faults) == 2
    assert len(channel(faults, "autopilot", "up", 0, rng).faults) == 1
    assert len(channel(faults, "autopilot", "down", 1, rng).faults) == 1
    assert len(channel(faults, "shared", "down", None, rng).faults) == 1


def write_links(tmp_path: Path, links: object) -> Path:
    data = yaml.safe_load((MISSIONS_DIR / "j3cub-triangle.yaml").read_text())
    data["links"] = links
    path = tmp_path / "faults.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_fault_sections_load_with_every_field(tmp_path: Path) -> None:
    path = write_links(
        tmp_path,
        {
            "fault_seed": 5,
            "faults": [
                {
                    "link": "autopilot",
                    "direction": "down",
                    "agents": [0, 2],
                    "messages": ["adsb_vehicle"],
                    "loss_percent": 10,
                    "burst": {"enter_bad_percent": 1, "leave_bad_percent": 30},
                    "delay_ms": 100,
                    "jitter_ms": 20,
                    "duplicate_percent": 1,
                    "reorder_percent": 5,
                    "corrupt_percent": 0.5,
                    "cuts_s": [[30, 40]],
                },
                {"link": "shared", "cuts_s": [[0, 10]]},
            ],
        },
    )
    links = load_mission(path).links
    assert links is not None and links.fault_seed == 5
    first, second = links.faults
    assert first.agents == (0, 2) and first.messages == ("ADSB_VEHICLE",)
    assert first.burst == BurstLoss(1.0, 30.0)
    assert first.cuts_s == ((30.0, 40.0),)
    assert second == LinkFault("shared", cuts_s=((0.0, 10.0),))


@pytest.mark.parametrize(
    ("fault", "key"),
    [
        ({"link": "autopilot", "loss_percent": 101}, r"links\.faults\[0\]\.loss_percent"),
        ({"link": "autopilot", "delay_ms": -1}, r"links\.faults\[0\]\.delay_ms"),
        ({"link": "autopilot", "cuts_s": [[20, 10]]}, r"links\.faults\[0\]\.cuts_s\[0\]"),
        ({"link": "autopilot", "direction": "sideways"}, r"links\.faults\[0\]\.direction"),
        ({"link": "radio"}, r"links\.faults\[0\]\.link"),
        ({"link": "autopilot", "agents": [7]}, r"links\.faults\[0\]\.agents"),
        ({"link": "autopilot", "los_percent": 10}, r"links\.faults\[0\]\.los_percent"),
        (
            {"link": "autopilot", "burst": {"enter_bad_percent": 5}},
            r"links\.faults\[0\]\.burst\.leave_bad_percent",
        ),
    ],
)
def test_bad_fault_settings_name_file_and_key(tmp_path: Path, fault: object, key: str) -> None:
    path = write_links(tmp_path, {"faults": [fault]})
    with pytest.raises(MissionError, match=r"faults\.yaml: " + key):
        load_mission(path)

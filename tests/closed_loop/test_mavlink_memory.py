"""The mission flown over MAVLink in one process (the in-memory network): exact and repeatable.

Each run is the JSBSim triangle of 6 behind its ArduPlane-like endpoints with one guidance
link per UAV, the same sans-I/O objects and bytes as ``formation run`` over UDP, on the
simulated clock. Nothing depends on the machine: the same inputs give the same bytes.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from closed_loop.mavlink_memory import memory_network
from closed_loop.mission_fleet import enu_state
from formation_cli.main import main
from guidance.gain_cache import designed_gains
from guidance.metrics import fit_formation
from guidance.mission import LinkFault, LinksConfig, Mission, load_mission
from mavlink_bridge.autopilot.fleet_vehicle import FLEET_STEP_S
from mavlink_bridge.companion.link import LinkPhase
from mavlink_bridge.wire.tlog import read_tlog
from tests.conftest import MISSIONS_DIR

MISSION = MISSIONS_DIR / "j3cub-triangle.yaml"
CACHE = Path(__file__).resolve().parents[2] / ".formation-cache" / "gains"


def fly(mission: Mission, out: Path, duration_s: float, seed: int = 0) -> None:
    design = designed_gains(mission, CACHE)
    network = memory_network(mission, design, seed=seed, tlog_dir=out)
    network.run(duration_s)
    assert all(link.phase is LinkPhase.STEERING for link in network.links)


def tlog_bytes(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.glob("*.tlog"))}


def decoded(path: Path) -> Iterator[tuple[int, mavlink.MAVLink_message]]:
    """(tlog stamp in us, decoded message) of every record of a tlog."""
    parser = mavlink.MAVLink(None)
    for stamp_us, packet in read_tlog(path):
        yield stamp_us, parser.decode(bytearray(packet))


def steering(directory: Path, agent: int) -> list[tuple[int, float]]:
    """(time_boot_ms, roll quaternion x) of every SET_ATTITUDE_TARGET the node sent."""
    return [
        (int(message.time_boot_ms), float(message.q[1]))
        for _, message in decoded(directory / f"guide-agent{agent}.tlog")
        if message.get_type() == "SET_ATTITUDE_TARGET"
    ]


def test_the_same_run_twice_writes_the_same_bytes_and_a_gain_change_changes_them(
    tmp_path: Path,
) -> None:
    mission = load_mission(MISSION)
    fly(mission, tmp_path / "a", 20.0)
    fly(mission, tmp_path / "b", 20.0)
    a, b = tlog_bytes(tmp_path / "a"), tlog_bytes(tmp_path / "b")
    assert sorted(a) == [f"guide-agent{i}.tlog" for i in range(6)] + [
        f"sysid{i}.tlog" for i in range(1, 7)
    ]
    assert a == b
    assert len(steering(tmp_path / "a", 0)) > 150
    changed = dataclasses.replace(mission, gain_scale=mission.gain_scale * 1.1)
    fly(changed, tmp_path / "c", 20.0)
    assert steering(tmp_path / "c", 0) != steering(tmp_path / "a", 0)


def test_replay_reproduces_an_in_memory_guidance_log_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fly(load_mission(MISSION), tmp_path, 20.0)
    status = main(
        [
            "--log-level",
            "WARNING",
            "replay",
            str(tmp_path / "guide-agent2.tlog"),
            "--mission",
            str(MISSION),
            "--agent",
            "2",
            "--cache-dir",
            str(CACHE),
        ]
    )
    out = capsys.readouterr().out
    assert status == 0, out
    line = next(x for x in out.splitlines() if " paired, " in x)
    paired = int(line.split()[0])
    assert paired > 150
    assert line.startswith(f"{paired} paired, {paired} identical, 0 beyond tolerance, 0 missing")


def test_every_packet_the_faults_drop_is_missing_from_the_receivers_log(tmp_path: Path) -> None:
    mission = load_mission(MISSION)
    faults = (
        LinkFault("autopilot", direction="down", agents=(0,), loss_percent=30.0),
        LinkFault("autopilot", direction="up", agents=(1,), cuts_s=((5.0, 8.0),)),
    )
    mission = dataclasses.replace(mission, links=LinksConfig(faults=faults, fault_seed=3))
    design = designed_gains(mission, CACHE)
    network = memory_network(mission, design, tlog_dir=tmp_path)
    stats = network.run(15.0)
    down0 = stats.channels["autopilot agent 0 down"]
    up1 = stats.channels["autopilot agent 1 up"]
    assert down0.lost > 0 and up1.cut > 0

    def packets(path: Path, system: int, component: int) -> int:
        return sum(
            (message.get_srcSystem(), message.get_srcComponent()) == (system, component)
            for _, message in decoded(path)
        )

    # Downlink of agent 0: what its endpoint sent, less what the node received.
    sent = packets(tmp_path / "sysid1.tlog", 1, 1)
    received = packets(tmp_path / "guide-agent0.tlog", 1, 1)
    assert sent - received == down0.dropped + network.in_flight("link", 0)
    # Uplink of agent 1: what its node sent, less what its endpoint received.
    sent = packets(tmp_path / "guide-agent1.tlog", 2, 191)
    received = packets(tmp_path / "sysid2.tlog", 2, 191)
    assert sent - received == up1.dropped + network.in_flight("endpoint", 1)


def adsb_reports(path: Path) -> dict[int, list[float]]:
    """The tlog stamp (simulated time in memory), s, of each ADSB_VEHICLE the guide
    received, by ICAO address."""
    out: dict[int, list[float]] = {}
    for stamp_us, message in decoded(path):
        if message.get_type() == "ADSB_VEHICLE":
            out.setdefault(int(message.ICAO_address), []).append(stamp_us / 1e6)
    return out


@pytest.mark.parametrize(
    ("links", "rate_hz", "expected_hz"),
    [
        (None, None, 1.0),  # the endpoint's default: ArduPilot's, about once a second
        (LinksConfig(adsb_rate_hz=4.0), None, 4.0),  # the mission's links section
        (LinksConfig(adsb_rate_hz=4.0), 2.0, 2.0),  # formation run --adsb-rate-hz
    ],
)
def test_each_guide_hears_each_other_aircraft_at_the_chosen_adsb_rate(
    tmp_path: Path, links: LinksConfig | None, rate_hz: float | None, expected_hz: float
) -> None:
    mission = dataclasses.replace(load_mission(MISSION), links=links)
    network = memory_network(
        mission, designed_gains(mission, CACHE), tlog_dir=tmp_path, adsb_rate_hz=rate_hz
    )
    network.run(10.0)
    reports = adsb_reports(tmp_path / "guide-agent0.tlog")
    assert len(reports) == 5  # every other aircraft of the six, never itself
    for times_s in reports.values():
        gaps_s = [b - a for a, b in itertools.pairwise(times_s)]
        assert len(gaps_s) >= 10.0 * expected_hz - 2
        # Each report lands on an endpoint tick: within a tick of the interval, and the
        # cycle is kept, so on average at the rate itself.
        assert all(abs(g - 1.0 / expected_hz) <= FLEET_STEP_S + 1e-5 for g in gaps_s)
        mean_s = (times_s[-1] - times_s[0]) / len(gaps_s)
        assert mean_s == pytest.approx(1.0 / expected_hz, abs=FLEET_STEP_S / len(gaps_s))


@pytest.mark.slow
def test_the_triangle_converges_over_mavlink_in_memory(tmp_path: Path) -> None:
    mission = load_mission(MISSION)
    design = designed_gains(mission, CACHE)
    network = memory_network(mission, design)
    assert mission.aircraft is not None
    origin = mission.aircraft.origin
    errors: list[float] = []

    def sample(t_s: float) -> None:
        if abs(t_s - round(t_s)) < 1e-6:
            state = enu_state(network.fleet.state(), origin)  # type: ignore[arg-type]
            fit = fit_formation(state.position_m[None, :, :2], mission.formation, True)
            errors.append(float(fit.relative_error[0]))

    network.run(90.0, progress=sample)
    assert errors[0] > 0.3  # it started far from the formation (fraction of its size)
    assert max(errors[-10:]) < 0.01, errors[-10:]

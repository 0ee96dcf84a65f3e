"""A ground station for the whole fleet (mavlink_bridge/autopilot/gcs.py, issue 9 item 7).

Sans-I/O routing against endpoints fed by hand, the socket adapter against a plain UDP
socket standing in for QGroundControl on its port, and MAVProxy as a multi-vehicle ground
station beside guidance links.
"""

from __future__ import annotations

import signal
import socket
import subprocess
from pathlib import Path

import pytest
from bridge_harness import GCS_COMPID, GCS_SYSID, make_harness
from client_helpers import Lines, mavproxy_script, start_mavproxy, stop_process
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_thread import SitlThread

from formation_cli.guide_lines import steering_line
from mavlink_bridge.autopilot.gcs import GcsConnectionError, GcsRouter, parse_gcs_connection
from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.logs.flight_log import decode_flight_log
from mavlink_bridge.wire.modes import PlaneMode
from tests.guide_process import guide_argv, start_guide
from tests.polling import wait_until

GPI = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
HEARTBEAT_PERIOD_S = 1.0
"""The endpoint's HEARTBEAT period (autopilot clock), s: how late a node hears of a mode."""


def _pack(gcs: mavlink.MAVLink, message: mavlink.MAVLink_message) -> bytes:
    packet = message.pack(gcs)
    gcs.seq = (gcs.seq + 1) % 256
    return bytes(packet)


def _set_mode(gcs: mavlink.MAVLink, target: int, mode: PlaneMode) -> bytes:
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return _pack(
        gcs,
        gcs.command_long_encode(
            target, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, flag, mode, 0, 0, 0, 0, 0
        ),
    )


def test_commands_reach_the_vehicle_they_target_and_replies_come_back() -> None:
    h = make_harness(3)
    router = GcsRouter(h.endpoints)
    gcs = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
    rx = mavlink.MAVLink(None)
    replies, valid = router.receive(_set_mode(gcs, 2, PlaneMode.LOITER), h.now_s)
    assert valid
    assert [e.mode for e in h.endpoints] == [PlaneMode.CRUISE, PlaneMode.LOITER, PlaneMode.CRUISE]
    decoded = [rx.decode(bytearray(p)) for p in replies]
    acks = [m for m in decoded if m.get_type() == "COMMAND_ACK"]
    assert [(a.get_srcSystem(), a.result) for a in acks] == [(2, mavlink.MAV_RESULT_ACCEPTED)]
    assert {m.get_srcSystem() for m in decoded} == {2}
    # target 0 (and messages without a target, such as the GCS's HEARTBEAT) go to all
    replies, _ = router.receive(_set_mode(gcs, 0, PlaneMode.LOITER), h.now_s)
    assert all(e.mode == PlaneMode.LOITER for e in h.endpoints)
    decoded = [rx.decode(bytearray(p)) for p in replies]
    acks = [m for m in decoded if m.get_type() == "COMMAND_ACK"]
    assert sorted(a.get_srcSystem() for a in acks) == [1, 2, 3]
    heartbeat = gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    before = router.counters.packets_routed
    router.receive(_pack(gcs, heartbeat), h.now_s)
    assert router.counters.packets_routed == before + 3
    # a system id that is not in the fleet is counted, garbage is no packet at all
    router.receive(_set_mode(gcs, 9, PlaneMode.GUIDED), h.now_s)
    assert router.counters.unknown_target == 1
    assert router.receive(b"\x00garbage", h.now_s) == ([], False)


def test_a_ground_stations_stream_request_never_slows_the_guidance_links_streams() -> None:
    h = make_harness(2)
    router = GcsRouter(h.endpoints)
    gcs = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
    # the guidance node asked vehicle 1 for GLOBAL_POSITION_INT at 20 Hz
    h.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 50_000, index=0)

    def rate_hz(index: int) -> float:
        ack = h.command_long(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, GPI, index=index)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        (interval,) = [m for m in h.received[index] if m.get_type() == "MESSAGE_INTERVAL"][-1:]
        return 1e6 / interval.interval_us if interval.interval_us > 0 else 0.0

    # MAVProxy's default: every stream at 4 Hz, to every vehicle (then stop: ignored)
    for start_stop in (1, 0):
        request = gcs.request_data_stream_encode(0, 0, mavlink.MAV_DATA_STREAM_ALL, 4, start_stop)
        router.receive(_pack(gcs, request), h.now_s)
    assert rate_hz(0) == pytest.approx(20.0)
    assert rate_hz(1) == pytest.approx(4.0)  # nobody asked vehicle 2 for more
    assert router.counters.stream_requests == 4


def test_connection_strings() -> None:
    assert parse_gcs_connection("udpout:127.0.0.1:14550").mode == "out"
    assert parse_gcs_connection("udpin:0.0.0.0:14550").mode == "in"
    for bad in ("tcp:127.0.0.1:5760", "udpout:127.0.0.1:x", "udpout::14550", "udpout:h:0"):
        with pytest.raises(GcsConnectionError):
            parse_gcs_connection(bad)


def test_a_listening_ground_station_sees_every_vehicle_beside_the_guidance_link() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as station:
        station.bind(("127.0.0.1", 0))
        station.settimeout(0.2)
        port = station.getsockname()[1]
        config = SitlConfig(base_port=0, speedup=4.0, gcs=f"udpout:127.0.0.1:{port}")
        with (
            SitlThread(line_abreast(3), config) as sitl,
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as node,
        ):
            node.bind(("127.0.0.1", 0))
            node.settimeout(0.2)
            gcs = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
            own = mavlink.MAVLink(None, 2, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
            # a guidance node on vehicle 2's own port asks for positions at 10 Hz
            ask = own.command_long_encode(
                2, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, GPI, 100_000, 0, 0, 0, 0, 0
            )
            node.sendto(_pack(own, ask), ("127.0.0.1", sitl.ports[1]))
            rx = mavlink.MAVLink(None)
            heartbeats: set[int] = set()
            station_from: set[tuple[str, int]] = set()

            def station_heard_all() -> bool:
                try:
                    data, addr = station.recvfrom(4096)
                except TimeoutError:
                    return False
                station_from.add(addr)
                message = rx.decode(bytearray(data))
                if message is not None and message.get_type() == "HEARTBEAT":
                    heartbeats.add(message.get_srcSystem())
                return heartbeats == {1, 2, 3}

            wait_until(station_heard_all, 20, "HEARTBEATs of sysid 1..3 at the ground station")
            assert len(station_from) == 1  # one socket for the whole fleet
            # the ground station's mode change for vehicle 2, sent back from where it listens
            station.sendto(_set_mode(gcs, 2, PlaneMode.LOITER), station_from.pop())
            endpoints = sitl.runner.endpoints
            wait_until(lambda: endpoints[1].mode == PlaneMode.LOITER, 10, "vehicle 2 in LOITER")
            assert endpoints[0].mode == endpoints[2].mode == PlaneMode.CRUISE
            # the guidance link still has its peer and its stream
            assert sitl.runner.protocols[1].peer == node.getsockname()
            node_rx = mavlink.MAVLink(None)

            def node_gets_position() -> bool:
                try:
                    message = node_rx.decode(bytearray(node.recv(4096)))
                except TimeoutError:
                    return False
                return message is not None and message.get_msgId() == GPI

            wait_until(node_gets_position, 10, "GLOBAL_POSITION_INT on the guidance link")
            assert sitl.runner.gcs is not None and sitl.runner.gcs.router.counters.packets_routed


@pytest.mark.slow
def test_mavproxy_sees_the_fleet_and_its_mode_change_reaches_vehicle_2_only(
    tmp_path: Path,
) -> None:
    if mavproxy_script() is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy): real-client test skipped")
    # The fleet binds the ground-station port (udpin, port 0: a free one) and MAVProxy
    # connects to it as it would to mavlink-router, seeing every vehicle on one link.
    config = SitlConfig(base_port=0, speedup=2.0, gcs="udpin:127.0.0.1:0")
    with SitlThread(line_abreast(3), config) as sitl:
        assert sitl.runner.gcs is not None and sitl.runner.gcs.port is not None
        proc = start_mavproxy(sitl.runner.gcs.port, tmp_path)
        try:
            out = Lines(proc)
            for system_id in (1, 2, 3):
                out.wait_for(f"Detected vehicle {system_id}:1", 30)
            assert proc.stdin is not None
            proc.stdin.write("vehicle 2\n")
            proc.stdin.flush()
            proc.stdin.write("mode LOITER\n")
            proc.stdin.flush()
            endpoints = sitl.runner.endpoints
            wait_until(lambda: endpoints[1].mode == PlaneMode.LOITER, 20, "vehicle 2 in LOITER")
            assert endpoints[0].mode == endpoints[2].mode == PlaneMode.CRUISE
            # no endpoint took MAVProxy for its guidance peer
            assert all(p.peer is None for p in sitl.runner.protocols)
        finally:
            if proc.stdin is not None:
                proc.stdin.close()
            stop_process(proc)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _guide(agent: int, port: int, log: Path) -> subprocess.Popen[str]:
    """``formation guide`` of the J3Cub triangle's agent ``agent`` on a stand-in aircraft."""
    with log.open("w") as stderr:
        return start_guide(
            guide_argv(port, agent=agent),
            subprocess.PIPE,
            stderr,
            stdin=subprocess.DEVNULL,
            text=True,
        )


@pytest.mark.slow
@pytest.mark.network
def test_a_pilots_mode_change_from_mavproxy_stops_only_that_vehicles_guidance(
    tmp_path: Path,
) -> None:
    # Issue 9 item 7: MAVProxy listening as a ground station (udpin, where the fleet's
    # --gcs udpout sends), `formation guide` flying vehicles 1 and 2; the pilot switches
    # vehicle 2 to LOITER from MAVProxy. Its node logs the change, stops steering and does
    # not take GUIDED back; vehicle 1's node steers on.
    if mavproxy_script() is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy): real-client test skipped")
    station_port = _free_udp_port()
    proxy = start_mavproxy(station_port, tmp_path, master="udpin")
    guides: list[subprocess.Popen[str]] = []
    config = SitlConfig(
        base_port=0,
        speedup=4.0,
        gcs=f"udpout:127.0.0.1:{station_port}",
        tlog_dir=tmp_path / "tlogs",
    )
    logs = [tmp_path / f"guide{agent}.log" for agent in (0, 1)]
    try:
        with SitlThread(line_abreast(3, spacing_m=100.0), config) as sitl:
            station = Lines(proxy)
            for system_id in (1, 2, 3):
                station.wait_for(f"Detected vehicle {system_id}:1", 30)
            guides = [_guide(agent, sitl.ports[agent], logs[agent]) for agent in (0, 1)]
            for agent, guide in enumerate(guides):
                Lines(guide, f"guide {agent}").wait_for(steering_line(agent), 60)
            endpoints = sitl.runner.endpoints
            assert endpoints[0].mode == endpoints[1].mode == PlaneMode.GUIDED
            # Past the node's grace after engaging (heartbeats may lag the engagement).
            engaged_s = sitl.runner.fleet.time_s
            wait_until(lambda: sitl.runner.fleet.time_s > engaged_s + 5.0, 20, "5 s of GUIDED")
            assert proxy.stdin is not None
            proxy.stdin.write("vehicle 2\n")
            proxy.stdin.flush()
            proxy.stdin.write("mode LOITER\n")
            proxy.stdin.flush()
            wait_until(lambda: endpoints[1].mode == PlaneMode.LOITER, 20, "vehicle 2 in LOITER")
            wait_until(
                lambda: "by someone else" in logs[1].read_text(), 10, "node 2 logging the change"
            )
            # 20 s of simulated time for the node to (wrongly) take GUIDED back.
            changed_s = sitl.runner.fleet.time_s
            wait_until(lambda: sitl.runner.fleet.time_s > changed_s + 20.0, 30, "20 s more")
            assert endpoints[1].mode == PlaneMode.LOITER
            assert endpoints[0].mode == PlaneMode.GUIDED
            assert all(g.poll() is None for g in guides)
    finally:
        for guide in guides:
            if guide.poll() is None:
                guide.send_signal(signal.SIGINT)
        statuses = [g.wait(timeout=15) for g in guides]
        if proxy.stdin is not None:
            proxy.stdin.close()
        stop_process(proxy)
    assert statuses == [0, 0]
    assert "by someone else" not in logs[0].read_text()
    # What the autopilots received, from their own logs (flight_log, the report's decoder).
    flight = decode_flight_log(sorted((tmp_path / "tlogs").glob("sysid*.tlog")))
    one, two = flight.aircraft[1], flight.aircraft[2]
    loiter_s = float(two.modes.time_s[two.modes.custom_mode == int(PlaneMode.LOITER)][0])
    assert two.modes.custom_mode[-1] == int(PlaneMode.LOITER)  # GUIDED never came back
    # Steering stops when the node hears of the change: the next HEARTBEAT, up to 1 s (of
    # the autopilot's clock) after the ACK of MAVProxy's command...
    late = two.bank_commands.time_s[two.bank_commands.time_s > loiter_s + HEARTBEAT_PERIOD_S + 0.5]
    assert late.size == 0, (late, loiter_s)
    # ...while vehicle 1 goes on receiving its 10 Hz attitude targets to the end.
    on_reference = one.clock.to_boot_s(two.clock.to_log_s([loiter_s]))[0]
    after = one.bank_commands.time_s[one.bank_commands.time_s > on_reference + 1.0]
    assert after.size > 100
    assert one.modes.custom_mode[-1] == int(PlaneMode.GUIDED)

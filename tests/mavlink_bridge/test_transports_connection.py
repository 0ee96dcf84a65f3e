"""Connection strings of `formation guide --link`: every pymavlink form, and clear refusals."""

from __future__ import annotations

import asyncio

import pytest

from mavlink_bridge.companion.connection import (
    DEFAULT_SERIAL_BAUD,
    Connection,
    ConnectionStringError,
    LinkOpenError,
    SerialConnection,
    TcpConnection,
    UdpConnection,
    parse_connection,
)
from mavlink_bridge.companion.stream_link import Backoff, BackoffConfig, BackoffConfigError
from mavlink_bridge.companion.transport import open_link
from mavlink_bridge.errors import MavlinkBridgeError

CASES: list[tuple[str, Connection]] = [
    # The SITL endpoint's and ArduPilot's udpin ports: the node sends first.
    ("udpout:127.0.0.1:15500", UdpConnection("out", "127.0.0.1", 15500, "udpout:127.0.0.1:15500")),
    # MAVSDK's spelling of the same.
    ("udpout://10.0.0.2:14550", UdpConnection("out", "10.0.0.2", 14550, "udpout://10.0.0.2:14550")),
    # Bind and answer whoever sent last; an empty host is every interface.
    ("udpin:0.0.0.0:14550", UdpConnection("in", "0.0.0.0", 14550, "udpin:0.0.0.0:14550")),
    ("udpin::14550", UdpConnection("in", "0.0.0.0", 14550, "udpin::14550")),
    # pymavlink's default direction for udp: is in.
    ("udp:127.0.0.1:14551", UdpConnection("in", "127.0.0.1", 14551, "udp:127.0.0.1:14551")),
    # sim_vehicle.py's default, mavlink-router's TCP server.
    ("tcp:127.0.0.1:5760", TcpConnection("client", "127.0.0.1", 5760, "tcp:127.0.0.1:5760")),
    ("tcp:localhost:5762", TcpConnection("client", "localhost", 5762, "tcp:localhost:5762")),
    # A server the autopilot side (a router's TCP client) connects to.
    ("tcpin:0.0.0.0:5770", TcpConnection("server", "0.0.0.0", 5770, "tcpin:0.0.0.0:5770")),
    ("tcpin::5770", TcpConnection("server", "0.0.0.0", 5770, "tcpin::5770")),
    # A bare device: the default baud.
    ("/dev/ttyUSB0", SerialConnection("/dev/ttyUSB0", DEFAULT_SERIAL_BAUD, "/dev/ttyUSB0")),
    # serial: with and without a baud.
    ("serial:/dev/ttyACM0", SerialConnection("/dev/ttyACM0", 57600, "serial:/dev/ttyACM0")),
    (
        "serial:/dev/ttyACM0:115200",
        SerialConnection("/dev/ttyACM0", 115200, "serial:/dev/ttyACM0:115200"),
    ),
    # pymavlink's DEVICE,BAUD: a Raspberry Pi's UART to the flight controller's TELEM2.
    ("/dev/ttyAMA0,921600", SerialConnection("/dev/ttyAMA0", 921600, "/dev/ttyAMA0,921600")),
    # A by-id path (long, with dashes and colons-free parts) and a Windows port.
    (
        "/dev/serial/by-id/usb-ArduPilot_fmuv3-if00,115200",
        SerialConnection(
            "/dev/serial/by-id/usb-ArduPilot_fmuv3-if00",
            115200,
            "/dev/serial/by-id/usb-ArduPilot_fmuv3-if00,115200",
        ),
    ),
    ("COM3,57600", SerialConnection("COM3", 57600, "COM3,57600")),
]


@pytest.mark.parametrize(("text", "expected"), CASES, ids=[c[0] for c in CASES])
def test_every_form_parses(text: str, expected: Connection) -> None:
    assert parse_connection(text) == expected


BAD: list[tuple[str, str]] = [
    # pymavlink's bare HOST:PORT is ambiguous (it means udpin there).
    ("127.0.0.1:14550", "unsupported connection '127.0.0.1:14550'"),
    # A misspelt prefix names the accepted forms.
    ("udpot:127.0.0.1:14550", "expected one of udpout:HOST:PORT"),
    ("tcp:127.0.0.1", "'tcp:127.0.0.1': expected HOST:PORT"),
    ("tcp:127.0.0.1:port", "port 'port' is not a number"),
    ("tcp:127.0.0.1:70000", "port 70000 out of range 1..65535"),
    ("tcp::5760", "tcp needs the host to connect to"),
    ("udpout::14550", "udpout needs the host to send to"),
    ("udpout:127.0.0.1:0", "port 0 out of range 1..65535"),
    ("serial:", "no serial device"),
    ("serial:/dev/ttyACM0:fast", "baud 'fast' is not a number"),
    ("/dev/ttyAMA0,-9600", "baud must be positive, got -9600"),
    ("/dev/ttyAMA0,", "baud '' is not a number"),
    ("", "unsupported connection ''"),
]


@pytest.mark.parametrize(("text", "message"), BAD, ids=[b[0] or "empty" for b in BAD])
def test_bad_strings_are_refused_naming_the_string(text: str, message: str) -> None:
    with pytest.raises(ConnectionStringError, match=message.replace("(", r"\(")) as info:
        parse_connection(text)
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, MavlinkBridgeError)


@pytest.mark.network
@pytest.mark.parametrize("text", ["udpout:nohost.invalid:1", "tcp:nohost.invalid:5760"])
def test_a_host_that_does_not_resolve_is_reported_as_such(text: str) -> None:
    async def _open() -> None:
        await open_link(text, lambda data: None)

    with pytest.raises(LinkOpenError, match=f"cannot resolve host 'nohost.invalid' in {text}"):
        asyncio.run(_open())


@pytest.mark.network
def test_a_taken_port_is_reported_naming_the_connection() -> None:
    async def _open_twice() -> None:
        first = await open_link("tcpin:127.0.0.1:0", lambda data: None)
        try:
            port = first.port  # type: ignore[union-attr]
            await open_link(f"tcpin:127.0.0.1:{port}", lambda data: None)
        finally:
            await first.close()

    with pytest.raises(LinkOpenError, match=r"cannot listen on tcpin:127\.0\.0\.1:\d+"):
        asyncio.run(_open_twice())


def test_backoff_doubles_up_to_its_cap_and_resets_after_a_success() -> None:
    backoff = Backoff(BackoffConfig(first_delay_s=0.25, factor=2.0, max_delay_s=1.5))
    assert [backoff.next_delay() for _ in range(5)] == [0.25, 0.5, 1.0, 1.5, 1.5]
    assert backoff.failures == 5
    backoff.reset()
    assert backoff.next_delay() == 0.25


def test_backoff_settings_are_checked() -> None:
    with pytest.raises(BackoffConfigError, match="first_delay_s <= max_delay_s"):
        BackoffConfig(first_delay_s=2.0, max_delay_s=1.0)

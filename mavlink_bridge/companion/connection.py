"""Connection strings of the node's links, in pymavlink's spelling (parsing only, no I/O).

==============================  ============================================================
``udpout:HOST:PORT``            send to HOST:PORT, take replies from there (the node sends
                                first: the SITL endpoint's and ArduPilot's ``udpin`` ports)
``udpin:HOST:PORT``             bind HOST:PORT, answer whoever sent last (an autopilot or a
``udp:HOST:PORT``               router sending to the companion computer; ``udp`` = ``udpin``
                                as pymavlink's default direction); an empty HOST is 0.0.0.0
``tcp:HOST:PORT``               TCP client (ArduPilot SITL's 5760, mavlink-router's 5760,
                                ``formation sitl --tcp-base-port``); reconnects with back-off
``tcpin:HOST:PORT``             TCP server, one client at a time (the newest replaces the
                                previous one); an empty HOST is 0.0.0.0
``serial:DEVICE``               serial port at :data:`DEFAULT_SERIAL_BAUD`
``serial:DEVICE:BAUD``          serial port at BAUD (``serial:/dev/ttyACM0:115200``)
``DEVICE,BAUD``                 pymavlink's form (``/dev/ttyAMA0,921600``)
``/dev/...`` or ``COMn``        a bare device path: serial at :data:`DEFAULT_SERIAL_BAUD`
==============================  ============================================================

pymavlink's bare ``HOST:PORT`` is refused: it means ``udpin`` there, and a user who meant
to send to that address would wait for a HEARTBEAT that never comes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from mavlink_bridge.errors import MavlinkBridgeError

DEFAULT_SERIAL_BAUD = 57600
"""Baud of a serial link given without one: ArduPilot's telemetry-port default
(SERIAL1_BAUD = 57) and MAVProxy's ``--baudrate`` default. (pymavlink's
``mavlink_connection`` defaults to 115200; a USB CDC port ignores the baud anyway.)"""
FORMS = (
    "udpout:HOST:PORT, udpin:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
    "serial:DEVICE[:BAUD], DEVICE,BAUD or a device path such as /dev/ttyUSB0"
)
"""The accepted forms, for help texts and error messages."""
_WINDOWS_PORT = re.compile(r"COM\d+", re.IGNORECASE)


class ConnectionStringError(MavlinkBridgeError, ValueError):
    """A connection string the node cannot use."""


class LinkOpenError(MavlinkBridgeError, OSError):
    """A well-formed connection that cannot be opened (host unknown, port taken)."""


@dataclass(frozen=True)
class UdpConnection:
    """``udpout:``, ``udpin:`` or ``udp:``."""

    mode: Literal["in", "out"]
    """"out": send to the address; "in": bind the address."""
    host: str
    port: int
    text: str
    """The connection string as given (for messages)."""


@dataclass(frozen=True)
class TcpConnection:
    """``tcp:`` (client) or ``tcpin:`` (server)."""

    mode: Literal["client", "server"]
    host: str
    port: int
    text: str
    """The connection string as given (for messages)."""


@dataclass(frozen=True)
class SerialConnection:
    """A serial device."""

    device: str
    baud: int
    """Bits per second."""
    text: str
    """The connection string as given (for messages)."""


Connection = UdpConnection | TcpConnection | SerialConnection


def _port(text: str, port_text: str, allow_zero: bool) -> int:
    try:
        port = int(port_text)
    except ValueError as err:
        raise ConnectionStringError(f"{text!r}: port {port_text!r} is not a number") from err
    low = 0 if allow_zero else 1
    if not low <= port <= 65535:
        raise ConnectionStringError(f"{text!r}: port {port} out of range {low}..65535")
    return port


def _baud(text: str, baud_text: str) -> int:
    try:
        baud = int(baud_text)
    except ValueError as err:
        raise ConnectionStringError(f"{text!r}: baud {baud_text!r} is not a number") from err
    if baud <= 0:
        raise ConnectionStringError(f"{text!r}: baud must be positive, got {baud}")
    return baud


def _host_port(text: str, rest: str) -> tuple[str, str]:
    host, sep, port_text = rest.rpartition(":")
    if not sep or ":" in host:
        raise ConnectionStringError(f"{text!r}: expected HOST:PORT after the prefix")
    return host.removeprefix("//"), port_text


def _serial(text: str, device: str, baud_text: str | None) -> SerialConnection:
    if not device:
        raise ConnectionStringError(f"{text!r}: no serial device")
    baud = DEFAULT_SERIAL_BAUD if baud_text is None else _baud(text, baud_text)
    return SerialConnection(device, baud, text)


def parse_connection(text: str) -> Connection:
    """Parse one connection string (forms in the module docstring).

    Raises :class:`ConnectionStringError` naming the string and what is wrong with it.
    """
    kind, sep, rest = text.partition(":")
    if sep and kind in ("udpout", "udpin", "udp"):
        host, port_text = _host_port(text, rest)
        if kind == "udpout":
            if not host:
                raise ConnectionStringError(f"{text!r}: udpout needs the host to send to")
            return UdpConnection("out", host, _port(text, port_text, allow_zero=False), text)
        return UdpConnection("in", host or "0.0.0.0", _port(text, port_text, True), text)
    if sep and kind in ("tcp", "tcpin"):
        host, port_text = _host_port(text, rest)
        if kind == "tcp":
            if not host:
                raise ConnectionStringError(f"{text!r}: tcp needs the host to connect to")
            return TcpConnection("client", host, _port(text, port_text, allow_zero=False), text)
        return TcpConnection("server", host or "0.0.0.0", _port(text, port_text, True), text)
    if sep and kind == "serial":
        device, sep, baud_text = rest.rpartition(":")
        if not sep:  # serial:DEVICE
            return _serial(text, rest, None)
        return _serial(text, device, baud_text)
    if text.startswith("/") or _WINDOWS_PORT.fullmatch(text.partition(",")[0]):
        device, sep, baud_text = text.partition(",")
        return _serial(text, device, baud_text if sep else None)
    raise ConnectionStringError(f"unsupported connection {text!r}: expected one of {FORMS}")

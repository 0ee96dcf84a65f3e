"""The node's stream links: TCP client, TCP server and serial port (asyncio adapters).

A stream has no datagram boundaries, so each connection's bytes go through
:class:`~mavlink_bridge.wire.framing.StreamSplitter` (by way of
:class:`~mavlink_bridge.wire.stream_protocol.PacketStreamProtocol`) and the link is handed the
whole packets of every chunk, back to back, as if they had come in one datagram.

- ``tcp:HOST:PORT`` and serial ports are *kept up*: when the connection fails or is lost
  (the SITL or mavlink-router restarted, the USB autopilot rebooted and its
  ``/dev/ttyACM0`` went away), :class:`ReconnectingLink` logs why, tries again at once and
  then after growing delays (:class:`Backoff`), and logs when the link is back and how
  long it was down. Packets sent while it is down are dropped, as on a radio that lost
  its peer: the autopilot's own failsafe covers the gap.
- ``tcpin:HOST:PORT`` (:class:`TcpServerLink`) serves one client at a time; a new client
  replaces the previous one (logged), since the node's one peer is its autopilot or
  router, and a half-open connection of its previous run must not lock it out.

The host of ``tcp:`` is resolved once at open, so that a name that does not resolve is
reported as such (:class:`~mavlink_bridge.companion.connection.LinkOpenError`) instead of
as a missing HEARTBEAT; a reconnection resolves it again.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from types import ModuleType

from mavlink_bridge.companion.connection import LinkOpenError, SerialConnection, TcpConnection
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire.stream_protocol import PacketStreamProtocol

logger = logging.getLogger(__name__)


class BackoffConfigError(MavlinkBridgeError, ValueError):
    """Reconnection delays that make no sense."""


@dataclass(frozen=True)
class BackoffConfig:
    """Delays between reconnection attempts."""

    first_delay_s: float = 0.25
    """Wait after the first failed attempt, s (the first attempt after a loss is at once)."""
    factor: float = 2.0
    """Each further failure multiplies the wait by this."""
    max_delay_s: float = 5.0
    """Longest wait, s: a restarted SITL or router is found within this of coming up."""

    def __post_init__(self) -> None:
        if not 0 < self.first_delay_s <= self.max_delay_s or not self.factor >= 1.0:
            raise BackoffConfigError(
                "back-off needs 0 < first_delay_s <= max_delay_s and factor >= 1, got "
                f"{self.first_delay_s}, {self.max_delay_s}, {self.factor}"
            )


class Backoff:
    """The delay before the next reconnection attempt (sans-I/O: no clock, no sleep)."""

    def __init__(self, config: BackoffConfig) -> None:
        self.config = config
        self._next_s = config.first_delay_s
        self.failures = 0
        """Failed attempts since the last success."""

    def next_delay(self) -> float:
        """An attempt failed: how long to wait before the next one, s."""
        delay = self._next_s
        self.failures += 1
        self._next_s = min(self._next_s * self.config.factor, self.config.max_delay_s)
        return delay

    def reset(self) -> None:
        """An attempt succeeded: the next failure waits ``first_delay_s`` again."""
        self._next_s = self.config.first_delay_s
        self.failures = 0


def _reason(exc: BaseException | None) -> str:
    if exc is None:
        return "closed by the peer"
    if isinstance(exc, OSError) and exc.errno:
        # asyncio says "Connect call failed ('127.0.0.1', 5760)"; the errno says why.
        return os.strerror(exc.errno)
    return str(exc) or type(exc).__name__


async def _check_resolves(host: str, port: int, text: str) -> None:
    loop = asyncio.get_running_loop()
    try:
        await loop.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as err:
        raise LinkOpenError(f"cannot resolve host {host!r} in {text}: {err.strerror}") from err


class ReconnectingLink:
    """A TCP client or serial link, reopened with back-off whenever it fails."""

    def __init__(
        self,
        connection: TcpConnection | SerialConnection,
        on_data: Callable[[bytes], None],
        backoff: BackoffConfig | None = None,
    ) -> None:
        """``on_data`` receives the whole packets of each received chunk."""
        self.connection = connection
        self._on_data = on_data
        self._backoff = Backoff(backoff or BackoffConfig())
        self._protocol: PacketStreamProtocol | None = None
        self._lost = asyncio.Event()
        self._lost_reason: str = ""
        self._task: asyncio.Task[None] | None = None
        self.problem: str | None = "not connected yet"
        """What keeps the link from carrying packets now; None while connected."""
        self.connections = 0
        """Connections made so far (1 after the first, 2 after one reconnection, ...)."""

    async def open(self) -> None:
        """Check what can be checked at once, then keep the link up in the background."""
        if isinstance(self.connection, TcpConnection):
            await _check_resolves(self.connection.host, self.connection.port, self.connection.text)
        else:
            _serial_module(self.connection)  # the library's absence is reported at once
        self._task = asyncio.create_task(self._maintain(), name=f"link {self.connection.text}")

    def send(self, packets: Iterable[bytes]) -> None:
        """Send to the peer (dropped while the link is down)."""
        if self._protocol is not None:
            self._protocol.send(packets)

    async def close(self) -> None:
        """Stop reconnecting and close the connection."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._protocol is not None:
            self._protocol.close()
            self._protocol = None

    def _data(self, protocol: PacketStreamProtocol, data: bytes) -> None:
        if protocol is self._protocol:
            self._on_data(data)

    def _lost_connection(self, protocol: PacketStreamProtocol, exc: Exception | None) -> None:
        if protocol is self._protocol:
            self._protocol = None
            self._lost_reason = _reason(exc)
            self._lost.set()

    async def _connect(self) -> PacketStreamProtocol:
        loop = asyncio.get_running_loop()
        connection = self.connection
        protocol = PacketStreamProtocol(self._data, self._lost_connection)
        if isinstance(connection, TcpConnection):
            await loop.create_connection(lambda: protocol, connection.host, connection.port)
        else:
            serial_asyncio_fast = _serial_module(connection)
            await serial_asyncio_fast.create_serial_connection(
                loop, lambda: protocol, connection.device, baudrate=connection.baud
            )
        return protocol

    async def _maintain(self) -> None:
        loop = asyncio.get_running_loop()
        text = self.connection.text
        down_since: float | None = None
        while True:
            try:
                protocol = await self._connect()
            except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
                delay = self._backoff.next_delay()
                self.problem = f"cannot open: {_reason(exc)}"
                log = logger.warning if self._backoff.failures == 1 else logger.info
                log("%s: %s; next attempt in %.2f s", text, self.problem, delay)
                await asyncio.sleep(delay)
                continue
            attempts = self._backoff.failures + 1
            self._backoff.reset()
            self._protocol = protocol
            self.connections += 1
            self.problem = None
            if down_since is None:
                logger.info("%s: connected", text)
            else:
                logger.warning(
                    "%s: link back after %.1f s (%d attempt%s)",
                    text,
                    loop.time() - down_since,
                    attempts,
                    "" if attempts == 1 else "s",
                )
            await self._lost.wait()
            self._lost.clear()
            down_since = loop.time()
            self.problem = f"link lost: {self._lost_reason}"
            logger.warning("%s: link lost (%s); reconnecting", text, self._lost_reason)


def _serial_module(connection: SerialConnection) -> ModuleType:
    try:
        import serial_asyncio_fast  # type: ignore[import-not-found, unused-ignore]
    except ImportError as err:
        raise LinkOpenError(
            f"{connection.text}: serial links need pyserial-asyncio-fast "
            "(pip install 'formation-guidance[companion]')"
        ) from err
    return serial_asyncio_fast


class TcpServerLink:
    """``tcpin:``: listens, and talks to the newest client (one at a time)."""

    def __init__(self, connection: TcpConnection, on_data: Callable[[bytes], None]) -> None:
        """``on_data`` receives the whole packets of each received chunk."""
        self.connection = connection
        self._on_data = on_data
        self._server: asyncio.Server | None = None
        self._client: PacketStreamProtocol | None = None
        self.clients = 0
        """Clients accepted so far."""

    @property
    def problem(self) -> str | None:
        """What keeps the link from carrying packets now; None while a client is there."""
        return None if self._client is not None else "no client has connected"

    @property
    def port(self) -> int:
        """The port listened on (useful with port 0)."""
        if self._server is None or not self._server.sockets:
            raise RuntimeError(f"{self.connection.text}: not listening")
        return int(self._server.sockets[0].getsockname()[1])

    async def open(self) -> None:
        """Listen (raises LinkOpenError when the host is unknown or the port taken)."""
        loop = asyncio.get_running_loop()
        text = self.connection.text
        await _check_resolves(self.connection.host, self.connection.port, text)
        try:
            self._server = await loop.create_server(
                lambda: PacketStreamProtocol(self._data, self._lost_client, self._made),
                self.connection.host,
                self.connection.port,
            )
        except OSError as err:
            raise LinkOpenError(f"cannot listen on {text}: {err.strerror or err}") from err
        logger.info("%s: listening on port %d", text, self.port)

    def send(self, packets: Iterable[bytes]) -> None:
        """Send to the current client (dropped while there is none)."""
        if self._client is not None:
            self._client.send(packets)

    async def close(self) -> None:
        """Stop listening and close the client's connection."""
        if self._server is not None:
            self._server.close()
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    def _made(self, protocol: PacketStreamProtocol) -> None:
        previous, self._client = self._client, protocol
        self.clients += 1
        if previous is not None:
            logger.warning(
                "%s: client %s replaces %s", self.connection.text, protocol.peer, previous.peer
            )
            previous.close()
        else:
            logger.info("%s: client %s connected", self.connection.text, protocol.peer)

    def _data(self, protocol: PacketStreamProtocol, data: bytes) -> None:
        if protocol is self._client:
            self._on_data(data)

    def _lost_client(self, protocol: PacketStreamProtocol, exc: Exception | None) -> None:
        if protocol is self._client:
            self._client = None
            logger.warning(
                "%s: client %s gone (%s); waiting for the next",
                self.connection.text,
                protocol.peer,
                _reason(exc),
            )

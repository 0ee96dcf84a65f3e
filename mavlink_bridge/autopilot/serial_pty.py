"""A pseudo-terminal wired to a SITL TCP port: the serial cable, for trying serial links.

A companion computer reaches its autopilot by a serial port (``/dev/ttyAMA0,921600``);
here a pty pair stands in for the cable, as ``socat pty,raw tcp:...`` would::

    formation sitl missions/j3cub-triangle.yaml --tcp-base-port 5760 &
    python -m mavlink_bridge.autopilot.serial_pty tcp:127.0.0.1:5760
    # prints: serial:/dev/pts/7:57600
    formation guide --mission missions/j3cub-triangle.yaml --agent 0 --link serial:/dev/pts/7

Bytes are relayed unchanged both ways, never decoded, and the terminal is raw (no echo,
no CR/LF translation). The baud printed is not simulated: a pty moves bytes as fast as
they come. The relay ends when the TCP peer closes or on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import signal
import sys
import tty

logger = logging.getLogger(__name__)

READ_SIZE = 4096
"""Largest read from either side, bytes."""


class PtyTcpBridge:
    """Relays between the master side of a new pty pair and a TCP connection."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        # Raw before anyone writes: a cooked pty echoes and turns LF into CR LF.
        tty.setraw(self._slave)
        tty.setraw(self._master)
        os.set_blocking(self._master, False)
        self.device = os.ttyname(self._slave)
        """The serial device a client opens (e.g. /dev/pts/7)."""
        self._writer: asyncio.StreamWriter | None = None
        self.to_tcp_bytes = 0
        self.to_pty_bytes = 0

    async def relay(self, host: str, port: int, stop: asyncio.Event) -> None:
        """Connect to ``host:port`` and relay until it closes or ``stop`` is set."""
        loop = asyncio.get_running_loop()
        reader, self._writer = await asyncio.open_connection(host, port)
        loop.add_reader(self._master, self._from_pty)
        try:
            stop_wait = asyncio.ensure_future(stop.wait())
            while not stop.is_set():
                read = asyncio.ensure_future(reader.read(READ_SIZE))
                await asyncio.wait({read, stop_wait}, return_when=asyncio.FIRST_COMPLETED)
                if not read.done():
                    read.cancel()
                    break
                data = read.result()
                if not data:
                    logger.info("tcp:%s:%d closed", host, port)
                    break
                await self._to_pty(data)
            stop_wait.cancel()
        finally:
            loop.remove_reader(self._master)
            self._writer.close()
            with contextlib.suppress(ConnectionError):
                await self._writer.wait_closed()

    def _from_pty(self) -> None:
        try:
            data = os.read(self._master, READ_SIZE)
        except BlockingIOError:
            return
        except OSError:  # EIO: no process has the slave open (the bridge keeps it open)
            return
        if data and self._writer is not None:
            self.to_tcp_bytes += len(data)
            self._writer.write(data)

    async def _to_pty(self, data: bytes) -> None:
        # A pty holds only about 4 KiB for its reader; when the serial side falls behind
        # (a busy machine), wait until it drains instead of dropping the rest of the chunk
        # mid-packet. TCP then holds the backlog, as the SITL's port buffer would a UART's.
        view = memoryview(data)
        loop = asyncio.get_running_loop()
        while view:
            try:
                written = os.write(self._master, view)
            except BlockingIOError:
                written = 0
            self.to_pty_bytes += written
            view = view[written:]
            if view:
                writable = loop.create_future()
                loop.add_writer(self._master, _resolve, writable)
                try:
                    await writable
                finally:
                    loop.remove_writer(self._master)

    def close(self) -> None:
        """Close both ends of the pty."""
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():  # the writer may fire again before it is removed
        future.set_result(None)


def main(argv: list[str] | None = None) -> int:
    """``python -m mavlink_bridge.autopilot.serial_pty tcp:HOST:PORT``; exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m mavlink_bridge.autopilot.serial_pty", description=__doc__
    )
    parser.add_argument("tcp", help="the SITL's TCP port, tcp:HOST:PORT")
    parser.add_argument("--baud", type=int, default=57600, help="baud printed in the string")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr)
    kind, _, rest = args.tcp.partition(":")
    host, _, port_text = rest.rpartition(":")
    if kind != "tcp" or not host or not port_text.isdigit():
        parser.error(f"expected tcp:HOST:PORT, got {args.tcp!r}")
    bridge = PtyTcpBridge()

    async def _main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        sys.stdout.write(f"serial:{bridge.device}:{args.baud}\n")
        sys.stdout.flush()
        await bridge.relay(host, int(port_text), stop)

    try:
        asyncio.run(_main())
    except OSError as exc:
        logger.error("cannot relay %s: %s", args.tcp, exc)
        return 1
    finally:
        bridge.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Runs a SitlRunner on its own event loop in a background thread, for socket tests."""

from __future__ import annotations

import asyncio
import threading
from types import TracebackType

from mavlink_bridge.autopilot.sitl import SitlConfig, SitlRunner, SitlStats
from mavlink_bridge.autopilot.vehicle import VehicleFleet


class SitlThread:
    """Context manager: serves ``fleet`` on free 127.0.0.1 ports until exit."""

    def __init__(self, fleet: VehicleFleet, config: SitlConfig) -> None:
        self.runner = SitlRunner(fleet, config)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self.stats: SitlStats | None = None
        self.ports: list[int] = []
        self._thread = threading.Thread(target=self._main, name="sitl", daemon=True)

    def _main(self) -> None:
        asyncio.run(self._serve())

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        try:
            await self.runner.start()
            self.ports = self.runner.ports
        except BaseException as exc:  # handed to the test thread, which re-raises it
            self._error = exc
            self._started.set()
            raise
        self._started.set()
        try:
            self.stats = await self.runner.run()
        finally:
            self.runner.close()

    def call(self, fn: object) -> None:
        """Run a callable on the SITL loop (thread-safe)."""
        assert self._loop is not None
        self._loop.call_soon_threadsafe(fn)  # type: ignore[arg-type]

    def __enter__(self) -> SitlThread:
        self._thread.start()
        if not self._started.wait(timeout=10.0):
            raise TimeoutError("SITL runner did not start within 10 s")
        if self._error is not None:
            raise self._error
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.runner.stop)
        self._thread.join(timeout=10.0)
        if self._thread.is_alive():
            raise TimeoutError("SITL runner did not stop within 10 s")

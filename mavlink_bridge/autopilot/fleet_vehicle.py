"""Adapter from ``fdm``'s JSBSim fleet to :class:`mavlink_bridge.autopilot.vehicle.VehicleFleet`.

The fleet already has the agreed shape (``step``, ``time_s``, ``state()``, ``envelope``,
``set_command``); only the command type differs, since ``fdm`` has its own
``AutopilotCommand`` with the same fields. ``fdm`` is imported on first use only, so this
package works (with the stand-in fleet) where ``fdm`` or JSBSim is absent.
"""

from __future__ import annotations

import importlib
from typing import Any

from mavlink_bridge.autopilot.vehicle import (
    AutopilotCommand,
    FlightEnvelope,
    VehicleFleetState,
    VehicleInterfaceError,
)

FLEET_STEP_S = 1.0 / 30.0
"""Simulated time per fleet step and endpoint tick for fdm's fleet, s: one cycle of its 30 Hz
autopilot (4 JSBSim steps), so a new command meets the next autopilot cycle; measured about
20 % faster than the runner's default 0.02 s with 10 aircraft (benchmarks/bench_sitl.py)."""


class FdmFleetVehicle:
    """Wraps an ``fdm`` fleet so the SITL runner can serve it."""

    def __init__(self, fleet: Any, command_type: Any | None = None) -> None:
        """``command_type``: fdm's AutopilotCommand class (found in ``fdm`` when None)."""
        for name in ("step", "time_s", "state", "envelope", "set_command"):
            if not hasattr(fleet, name):
                raise VehicleInterfaceError(f"fleet {type(fleet).__name__} has no {name!r}")
        self._fleet = fleet
        if command_type is None:
            fdm = importlib.import_module("fdm")
            command_type = getattr(fdm, "AutopilotCommand", None)
            if command_type is None:
                raise VehicleInterfaceError("module fdm has no AutopilotCommand")
        self._command_type = command_type

    @property
    def fdm_fleet(self) -> Any:
        """The wrapped ``fdm`` fleet itself (for what reads its own state type)."""
        return self._fleet

    @property
    def time_s(self) -> float:
        """Simulated time of the fleet, s."""
        return float(self._fleet.time_s)

    @property
    def envelope(self) -> FlightEnvelope:
        """The airframe limits (fdm's envelope object, read as is)."""
        envelope: FlightEnvelope = self._fleet.envelope
        return envelope

    def step(self, dt_s: float) -> None:
        """Advance the JSBSim fleet by ``dt_s`` simulated seconds."""
        self._fleet.step(dt_s)

    def set_command(self, index: int, command: AutopilotCommand) -> None:
        """Pass a command on as fdm's AutopilotCommand (same fields, same units)."""
        self._fleet.set_command(
            index,
            self._command_type(
                airspeed_m_s=command.airspeed_m_s,
                altitude_msl_m=command.altitude_msl_m,
                turn_rate_ned_rad_s=command.turn_rate_ned_rad_s,
                bank_rad=command.bank_rad,
            ),
        )

    def release_thread(self) -> None:
        """Hand JSBSim its default logger back in the calling thread, before it ends.

        ``fdm`` routes JSBSim's output to ``logging`` through a per-thread JSBSim logger
        that holds a Python object, and thread exit is where that goes wrong (jsbsim
        1.3.3): a bare thread that installed fdm's bridge and ended segfaulted, and
        stepping the fleet through asyncio's default executor aborted the interpreter at
        loop shutdown ("PyThreadState_Get: the function must be called with the GIL
        held"). The SITL runner therefore steps in one worker thread of its own and calls
        this in it before ending it. Not needed in the thread that built the fleet.
        """
        jsbsim = importlib.import_module("jsbsim")
        jsbsim.set_logger(jsbsim.DefaultLogger())

    def state(self) -> VehicleFleetState:
        """fdm's fleet state (a frozen dataclass of (n, ...) arrays), read as is."""
        state: VehicleFleetState = self._fleet.state()
        return state

"""Re-record the golden flight in tests/data/j3cub-flight/ (or anywhere with --out).

A JSBSim fleet of the mission (6 J3Cub by default) is served by the SITL runner on free
127.0.0.1 ports, each aircraft logging its link to sysid<N>.tlog. A scripted pymavlink
ground station, one UDP link per aircraft, asks for telemetry at low rates, switches to
GUIDED and steers: the first half of the fleet with roll-only SET_ATTITUDE_TARGET banks,
the rest with SET_POSITION_TARGET_LOCAL_NED velocity + yaw rate, with speed changes by
COMMAND_INT GUIDED_CHANGE_SPEED and COMMAND_LONG DO_CHANGE_SPEED and a final mode change
to LOITER. Written next to the logs:

- ``mission.yaml``: a copy of the mission flown (``formation report`` reads it);
- ``script.json``: every steering message and command the script sent, with the
  simulated time it was sent at (the decoder's tests compare against it);
- ``truth.json``: the fleet's state in the mission's ENU frame at 1 Hz of simulated time,
  straight from the flight dynamics (the report's tests compare against it).

Usage (from the repository root)::

    .venv/bin/python tests/data/record_flight.py            # the committed recording
    .venv/bin/python tests/data/record_flight.py --out /tmp/x --duration-s 10
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import shutil
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from closed_loop.mission_fleet import build_fleet, enu_state  # noqa: E402
from guidance.mission import Mission, load_mission  # noqa: E402
from mavlink_bridge.autopilot.adsb import AdsbConfig  # noqa: E402
from mavlink_bridge.autopilot.fleet_vehicle import FdmFleetVehicle  # noqa: E402
from mavlink_bridge.autopilot.sitl import SitlConfig, SitlRunner  # noqa: E402
from mavlink_bridge.wire.modes import PlaneMode  # noqa: E402

logger = logging.getLogger("record_flight")

UNIX_TIME_AT_START_S = 1_767_225_600.0
"""2026-01-01 00:00:00 UTC: simulated time 0 of the recording (fixed, so logs compare)."""
STREAM_RATES_HZ = {
    mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE: 4.0,
    mavutil.mavlink.MAVLINK_MSG_ID_VFR_HUD: 2.0,
}
"""Telemetry asked for by SET_MESSAGE_INTERVAL (low rates keep tests/data small)."""
STEERING_RATE_HZ = 2.0
"""Steering messages per simulated second (the autopilot drops steering after 3 s)."""
TRUTH_RATE_HZ = 1.0
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190
MAV_CMD_GUIDED_CHANGE_SPEED = 43000
SPEED_TYPE_AIRSPEED = 0.0
TAIL_S = 8.0
"""Simulated time logged after the steering ends (the others lapse to a loiter after 3 s)."""
POLL_TIMEOUT_S = 20.0
"""Wall-clock limit on waiting for any one reply."""


@dataclass(frozen=True)
class Leg:
    """What one aircraft is steered with from ``start_s`` (s after GUIDED) on."""

    start_s: float
    bank_deg: float | None = None
    yaw_rate_rad_s: float | None = None
    speed_m_s: float | None = None
    """Speed of the velocity form (m/s); with a bank, the speed command sent at the leg's
    start (GUIDED_CHANGE_SPEED for even agents, DO_CHANGE_SPEED for odd), or None."""


def flight_plan(agent_count: int, cruise_m_s: float) -> list[list[Leg]]:
    """The steering of each aircraft: banks for the first half, velocity + yaw rate after."""
    plans: list[list[Leg]] = []
    half = (agent_count + 1) // 2
    for k in range(agent_count):
        sign = 1.0 if k % 2 == 0 else -1.0
        if k < half:
            plans.append(
                [
                    Leg(0.0, bank_deg=sign * (10.0 + 5.0 * k)),
                    Leg(0.4, bank_deg=-sign * 15.0, speed_m_s=cruise_m_s - 3.0 + k),
                    Leg(0.7, bank_deg=0.0),
                ]
            )
        else:
            plans.append(
                [
                    Leg(0.0, yaw_rate_rad_s=sign * 0.08, speed_m_s=cruise_m_s),
                    Leg(0.4, yaw_rate_rad_s=-sign * 0.05, speed_m_s=cruise_m_s + 3.0),
                    Leg(0.7, yaw_rate_rad_s=0.0, speed_m_s=cruise_m_s - 2.0),
                ]
            )
    return plans


class TruthFleet:
    """Wraps the fleet and samples its ENU state every 1/TRUTH_RATE_HZ simulated seconds."""

    def __init__(self, inner: FdmFleetVehicle, mission: Mission) -> None:
        self._inner = inner
        if mission.aircraft is None:
            raise ValueError(f"{mission.source}: the mission has no aircraft section")
        self._origin = mission.aircraft.origin
        self.samples: list[dict[str, Any]] = []
        self._next_s = 0.0
        self._sample()

    def _sample(self) -> None:
        state = self._inner.state()
        enu = enu_state(state, self._origin)  # type: ignore[arg-type]
        self.samples.append(
            {
                "time_s": self._inner.time_s,
                "position_enu_m": np.round(enu.position_m, 4).tolist(),
                "yaw_enu_rad": np.round(enu.yaw_rad, 6).tolist(),
                "roll_rad": np.round(np.asarray(state.attitude_rad)[:, 0], 6).tolist(),
                "airspeed_m_s": np.round(np.asarray(state.airspeed_m_s), 4).tolist(),
            }
        )
        self._next_s += 1.0 / TRUTH_RATE_HZ

    @property
    def time_s(self) -> float:
        return self._inner.time_s

    @property
    def envelope(self) -> Any:
        return self._inner.envelope

    def step(self, dt_s: float) -> None:
        self._inner.step(dt_s)
        if self._inner.time_s >= self._next_s - 1e-9:
            self._sample()

    def set_command(self, index: int, command: Any) -> None:
        self._inner.set_command(index, command)

    def state(self) -> Any:
        return self._inner.state()


class RunnerThread:
    """The SITL runner on its own event loop in a background thread."""

    def __init__(self, runner: SitlRunner) -> None:
        self.runner = runner
        self._loop: asyncio.AbstractEventLoop | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._serve()), daemon=True)

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        try:
            await self.runner.start()
        except BaseException as exc:
            self._error = exc
            self._started.set()
            raise
        self._started.set()
        try:
            await self.runner.run()
        finally:
            self.runner.close()

    def __enter__(self) -> RunnerThread:
        self._thread.start()
        if not self._started.wait(timeout=60.0):
            raise TimeoutError("SITL runner did not start within 60 s")
        if self._error is not None:
            raise self._error
        return self

    def __exit__(self, *exc: object) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.runner.stop)
        self._thread.join(timeout=30.0)
        if self._thread.is_alive():
            raise TimeoutError("SITL runner did not stop within 30 s")


def _wait_for(conn: Any, type_name: str, what: str, predicate: Any = None) -> Any:
    deadline = time.monotonic() + POLL_TIMEOUT_S
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=type_name, blocking=True, timeout=0.2)
        if msg is not None and (predicate is None or predicate(msg)):
            return msg
        conn.mav.heartbeat_send(
            mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
        )
    raise TimeoutError(f"no {what} within {POLL_TIMEOUT_S} s")


def _command_long(conn: Any, sysid: int, command: int, *params: float) -> None:
    padded = [*params, *([0.0] * (7 - len(params)))]
    conn.mav.command_long_send(sysid, 1, command, 0, *padded)
    _wait_for(
        conn,
        "COMMAND_ACK",
        f"COMMAND_ACK of {command} from sysid {sysid}",
        lambda m: m.command == command,
    )


def record(
    mission_path: Path, out: Path, duration_s: float, speedup: float, agents: int | None
) -> dict[str, Any]:
    """Fly and log; returns what was written (paths, counts)."""
    mission = load_mission(mission_path)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("sysid*.tlog"):
        old.unlink()  # the writer appends
    shutil.copyfile(mission_path, out / "mission.yaml")
    logger.info("building the JSBSim fleet of %s", mission.name)
    fleet = TruthFleet(FdmFleetVehicle(build_fleet(mission)), mission)
    n = mission.agent_count if agents is None else agents
    config = SitlConfig(
        base_port=0,
        speedup=speedup,
        tlog_dir=out,
        unix_time_at_start_s=UNIX_TIME_AT_START_S,
        adsb=AdsbConfig(rate_hz=1.0),
    )
    runner = SitlRunner(fleet, config)  # type: ignore[arg-type]
    cruise = mission.law.speed_m_s
    plans = flight_plan(mission.agent_count, cruise)
    sent: list[dict[str, Any]] = []
    with RunnerThread(runner):
        conns = []
        for index, port in enumerate(runner.ports[:n]):
            conn = mavutil.mavlink_connection(
                f"udpout:127.0.0.1:{port}",
                source_system=GCS_SYSTEM_ID,
                source_component=GCS_COMPONENT_ID,
                dialect="ardupilotmega",
            )
            conn.mav.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            _wait_for(conn, "HEARTBEAT", f"HEARTBEAT of sysid {index + 1}")
            for message_id, rate_hz in STREAM_RATES_HZ.items():
                _command_long(
                    conn,
                    index + 1,
                    mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    message_id,
                    1e6 / rate_hz,
                )
            conns.append(conn)
        for index, conn in enumerate(conns):
            _command_long(
                conn,
                index + 1,
                mavutil.mavlink.MAV_CMD_DO_SET_MODE,
                mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                PlaneMode.GUIDED,
            )
            sent.append(
                {"sysid": index + 1, "time_s": fleet.time_s, "kind": "mode", "mode": "GUIDED"}
            )
        guided_s = fleet.time_s
        end_s = guided_s + duration_s
        next_send = [guided_s] * n
        leg_index = [-1] * n
        logger.info("GUIDED at %.2f s; steering for %.0f s", guided_s, duration_s)
        while fleet.time_s < end_s:
            now_s = fleet.time_s
            for k, conn in enumerate(conns):
                while conn.recv_match(blocking=False) is not None:
                    pass  # keep the socket drained
                if now_s < next_send[k]:
                    continue
                next_send[k] += 1.0 / STEERING_RATE_HZ
                legs = plans[k]
                current = max(
                    i for i, leg in enumerate(legs) if leg.start_s * duration_s <= now_s - guided_s
                )
                leg = legs[current]
                sysid = k + 1
                if current != leg_index[k]:
                    leg_index[k] = current
                    if leg.bank_deg is not None and leg.speed_m_s is not None:
                        if k % 2 == 0:
                            conn.mav.command_int_send(
                                sysid, 1, 0, MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0,
                                SPEED_TYPE_AIRSPEED, leg.speed_m_s, 0, 0, 0, 0, 0,
                            )  # fmt: skip
                            kind = "guided_change_speed"
                        else:
                            conn.mav.command_long_send(
                                sysid, 1, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, 0,
                                SPEED_TYPE_AIRSPEED, leg.speed_m_s, -1, 0, 0, 0, 0,
                            )  # fmt: skip
                            kind = "do_change_speed"
                        sent.append(
                            {"sysid": sysid, "time_s": now_s, "kind": kind,
                             "speed_m_s": leg.speed_m_s}
                        )  # fmt: skip
                if leg.bank_deg is not None:
                    bank = math.radians(leg.bank_deg)
                    q = [math.cos(bank / 2), math.sin(bank / 2), 0.0, 0.0]
                    conn.mav.set_attitude_target_send(0, sysid, 1, 198, q, 0, 0, 0, 0.5)
                    sent.append({"sysid": sysid, "time_s": now_s, "kind": "bank", "bank_rad": bank})
                else:
                    if leg.speed_m_s is None or leg.yaw_rate_rad_s is None:
                        raise ValueError(f"leg {leg} has neither a bank nor a velocity")
                    track = math.radians(90.0)
                    vn, ve = leg.speed_m_s * math.cos(track), leg.speed_m_s * math.sin(track)
                    conn.mav.set_position_target_local_ned_send(
                        0, sysid, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 1479,
                        0, 0, 0, vn, ve, 0, 0, 0, 0, 0, leg.yaw_rate_rad_s,
                    )  # fmt: skip
                    sent.append(
                        {"sysid": sysid, "time_s": now_s, "kind": "velocity",
                         "speed_m_s": leg.speed_m_s, "yaw_rate_rad_s": leg.yaw_rate_rad_s}
                    )  # fmt: skip
            time.sleep(0.002)
        last = conns[-1]
        _command_long(
            last,
            n,
            mavutil.mavlink.MAV_CMD_DO_SET_MODE,
            mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            PlaneMode.LOITER,
        )
        sent.append({"sysid": n, "time_s": fleet.time_s, "kind": "mode", "mode": "LOITER"})
        loiter_until = fleet.time_s + TAIL_S
        while fleet.time_s < loiter_until:
            for conn in conns:
                while conn.recv_match(blocking=False) is not None:
                    pass
            time.sleep(0.01)
        for conn in conns:
            conn.close()
    script = {
        "mission": mission.name,
        "agents": n,
        "unix_time_at_start_s": UNIX_TIME_AT_START_S,
        "guided_at_s": guided_s,
        "duration_s": duration_s,
        "stream_rates_hz": {str(k): v for k, v in STREAM_RATES_HZ.items()},
        "sent": sent,
    }
    (out / "script.json").write_text(
        json.dumps(script, separators=(",", ":")) + "\n", encoding="utf-8"
    )
    truth = {"rate_hz": TRUTH_RATE_HZ, "samples": fleet.samples}
    (out / "truth.json").write_text(
        json.dumps(truth, separators=(",", ":")) + "\n", encoding="utf-8"
    )
    sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir())}
    return {"out": str(out), "messages_sent": len(sent), "sizes_bytes": sizes}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", type=Path, default=ROOT / "missions" / "j3cub-triangle.yaml")
    parser.add_argument("--out", type=Path, default=ROOT / "tests" / "data" / "j3cub-flight")
    parser.add_argument("--duration-s", type=float, default=90.0, help="steering time, s")
    parser.add_argument("--speedup", type=float, default=8.0, help="simulated s per wall s")
    parser.add_argument("--agents", type=int, default=None, help="steer only the first N")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    result = record(args.mission, args.out, args.duration_s, args.speedup, args.agents)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

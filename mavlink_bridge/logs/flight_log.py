"""Flight logs: the .tlog files of a run decoded into per-aircraft arrays.

A run leaves one .tlog per aircraft link (the SITL endpoint logs everything it sent and
everything it received that framed and passed its CRC; a ground station's log of a real
flight holds the same). :func:`decode_flight_log` reads them tolerantly (damaged spans are
skipped and reported, see :mod:`mavlink_bridge.wire.tlog`) and sorts the messages by system id:

- telemetry, attributed to the system that sent it: GLOBAL_POSITION_INT (position, NED
  velocity, heading), ATTITUDE (roll, pitch, yaw, body yaw rate), VFR_HUD (airspeed,
  ground speed, climb rate), HEARTBEAT (mode changes), COMMAND_ACK (command results);
- commands, attributed to the system they target: SET_ATTITUDE_TARGET with roll forced
  (the bank), SET_POSITION_TARGET_LOCAL_NED velocity + yaw rate, and the speed commands
  COMMAND_LONG/COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED and MAV_CMD_DO_CHANGE_SPEED.

Every array is on the autopilot's own clock, ``time_s`` = time_boot_ms / 1000. Messages
without a boot time (VFR_HUD, HEARTBEAT, the commands) are placed on it through their
tlog stamps: the (tlog stamp, time_boot_ms) pairs of the ATTITUDE and GLOBAL_POSITION_INT
records around them give the offset between the two clocks, interpolated linearly between
records and held beyond the first and last (:class:`ClockMap`). The tlog's own clock (Unix
time) is common to every aircraft of a run and is what aligns them.

Frames: positions are geodetic (radians, altitude above mean sea level), velocities NED,
heading and yaw compass (NED yaw, clockwise from north), turn rates positive clockwise.
Turn to ENU with :mod:`guidance.frames` (:meth:`PositionTrack.enu_m`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.frames import GeodeticOrigin, geodetic_to_enu_m
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.ardupilot import (
    LOCAL_FRAMES,
    MAV_CMD_GUIDED_CHANGE_SPEED,
    is_velocity_yaw_rate_mask,
)
from mavlink_bridge.wire.messages import decode_global_position
from mavlink_bridge.wire.tlog import TlogDamage, scan_tlog

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SPEED_COMMAND_IDS = frozenset({MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_DO_CHANGE_SPEED})
_MODE_COMMAND_IDS = frozenset({mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAVLINK_MSG_ID_SET_MODE})
"""COMMAND_ACK.command of a mode change: DO_SET_MODE, or 11 for the SET_MODE message."""
_AIRSPEED_SPEED_TYPES = frozenset({0.0, 2.0})
"""DO_CHANGE_SPEED param1 values that set an airspeed (0 airspeed, 2 climb speed)."""
_MS_PER_UINT32 = 2**32


class FlightLogError(MavlinkBridgeError, ValueError):
    """The logs of a run hold no usable telemetry, or a strict read met damage."""


def _array(values: ArrayLike, width: int = 0) -> FloatArray:
    out = np.asarray(values, dtype=float)
    if out.size == 0:
        out = np.zeros((0, width) if width else (0,))
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ClockMap:
    """The autopilot's boot clock against the tlog's Unix clock, from telemetry records."""

    log_time_s: FloatArray
    """(k,) tlog stamps of records that carry time_boot_ms, Unix s, increasing."""
    offset_s: FloatArray
    """(k,) tlog stamp minus boot time of those records, s."""

    def to_boot_s(self, log_time_s: Iterable[float] | FloatArray) -> FloatArray:
        """Boot time (s) of tlog stamps (Unix s): offset interpolated, held at the ends."""
        t = np.asarray(log_time_s, dtype=float)
        if self.log_time_s.size == 0:
            return np.full(t.shape, np.nan)
        return np.asarray(t - np.interp(t, self.log_time_s, self.offset_s))

    def to_log_s(self, boot_time_s: Iterable[float] | FloatArray) -> FloatArray:
        """Tlog (Unix) time, s, of boot times (s): the inverse of :meth:`to_boot_s`."""
        b = np.asarray(boot_time_s, dtype=float)
        if self.log_time_s.size == 0:
            return np.full(b.shape, np.nan)
        boot = self.log_time_s - self.offset_s
        return np.asarray(b + np.interp(b, boot, self.offset_s))


@dataclass(frozen=True, eq=False)
class PositionTrack:
    """GLOBAL_POSITION_INT of one aircraft."""

    time_s: FloatArray
    """(T,) boot time, s."""
    latitude_rad: FloatArray
    """(T,) geodetic latitude, rad."""
    longitude_rad: FloatArray
    """(T,) longitude, rad."""
    altitude_msl_m: FloatArray
    """(T,) altitude above mean sea level, m."""
    relative_altitude_m: FloatArray
    """(T,) altitude above home, m."""
    velocity_ned_m_s: FloatArray
    """(T, 3) ground velocity north, east, down, m/s."""
    heading_rad: FloatArray
    """(T,) compass heading, rad (NaN where the autopilot sent 'unknown')."""

    @property
    def course_rad(self) -> FloatArray:
        """(T,) course over ground, compass rad, from the NED velocity."""
        v = self.velocity_ned_m_s
        return np.asarray(np.arctan2(v[:, 1], v[:, 0]))

    def enu_m(self, origin: GeodeticOrigin) -> FloatArray:
        """(T, 3) east, north, up from ``origin``, m (guidance.frames, WGS84)."""
        return geodetic_to_enu_m(
            self.latitude_rad, self.longitude_rad, self.altitude_msl_m, origin
        ).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class AttitudeTrack:
    """ATTITUDE of one aircraft."""

    time_s: FloatArray
    """(T,) boot time, s."""
    roll_rad: FloatArray
    """(T,) roll, rad, positive right wing down."""
    pitch_rad: FloatArray
    """(T,) pitch, rad, positive nose up."""
    yaw_rad: FloatArray
    """(T,) yaw (compass heading), rad, in [-pi, pi)."""
    yaw_rate_rad_s: FloatArray
    """(T,) body yaw rate r (ATTITUDE yawspeed), rad/s, positive clockwise."""


@dataclass(frozen=True, eq=False)
class AirDataTrack:
    """VFR_HUD of one aircraft."""

    time_s: FloatArray
    """(T,) boot time (from the tlog stamps), s."""
    airspeed_m_s: FloatArray
    """(T,) airspeed, m/s."""
    groundspeed_m_s: FloatArray
    """(T,) ground speed, m/s."""
    climb_rate_m_s: FloatArray
    """(T,) climb rate, m/s, positive up."""


@dataclass(frozen=True, eq=False)
class BankCommands:
    """Roll-only SET_ATTITUDE_TARGET received by one aircraft."""

    time_s: FloatArray
    """(k,) boot time of receipt, s."""
    bank_rad: FloatArray
    """(k,) commanded roll of the quaternion, rad, positive right wing down."""


@dataclass(frozen=True, eq=False)
class VelocityCommands:
    """SET_POSITION_TARGET_LOCAL_NED velocity + yaw rate received by one aircraft."""

    time_s: FloatArray
    """(k,) boot time of receipt, s."""
    velocity_ned_m_s: FloatArray
    """(k, 3) commanded velocity, NED, m/s."""
    yaw_rate_rad_s: FloatArray
    """(k,) commanded yaw rate, rad/s, positive clockwise."""

    @property
    def speed_m_s(self) -> FloatArray:
        """(k,) commanded speed |v|, m/s (the airspeed target)."""
        return np.asarray(np.linalg.norm(self.velocity_ned_m_s, axis=1))


@dataclass(frozen=True, eq=False)
class SpeedCommands:
    """GUIDED_CHANGE_SPEED and DO_CHANGE_SPEED (COMMAND_LONG or COMMAND_INT) received."""

    time_s: FloatArray
    """(k,) boot time of receipt, s."""
    speed_m_s: FloatArray
    """(k,) commanded airspeed, m/s."""
    command: IntArray
    """(k,) MAV_CMD id (43000 GUIDED_CHANGE_SPEED, 178 DO_CHANGE_SPEED)."""
    result: IntArray
    """(k,) MAV_RESULT of the matching COMMAND_ACK, -1 when none was logged."""

    @property
    def accepted(self) -> NDArray[np.bool_]:
        """(k,) whether the autopilot acknowledged the command as ACCEPTED."""
        return np.asarray(self.result == mavlink.MAV_RESULT_ACCEPTED)


@dataclass(frozen=True, eq=False)
class ModeChanges:
    """The flight mode (HEARTBEAT custom_mode) each time it changed, first one included."""

    time_s: FloatArray
    """(k,) boot time of the change, s: of the ACCEPTED mode command (DO_SET_MODE or
    SET_MODE) logged since the last HEARTBEAT in the old mode, or else of the first
    HEARTBEAT in the new mode (which comes at 1 Hz)."""
    custom_mode: IntArray
    """(k,) ArduPilot custom_mode (see mavlink_bridge.wire.modes.PlaneMode)."""

    def mode_at(self, time_s: float) -> int | None:
        """The mode in force at ``time_s`` (None before the first HEARTBEAT)."""
        k = int(np.searchsorted(self.time_s, time_s, side="right")) - 1
        return None if k < 0 else int(self.custom_mode[k])


@dataclass(frozen=True, eq=False)
class AircraftLog:
    """Everything the logs hold about one system id."""

    system_id: int
    """MAVLink system id (agent index + 1 in this project)."""
    clock: ClockMap
    """Boot clock against the tlog clock."""
    position: PositionTrack
    attitude: AttitudeTrack
    air_data: AirDataTrack
    bank_commands: BankCommands
    velocity_commands: VelocityCommands
    speed_commands: SpeedCommands
    modes: ModeChanges
    sources: tuple[Path, ...]
    """The .tlog files the system's messages came from."""


@dataclass(frozen=True, eq=False)
class FlightLog:
    """The decoded logs of a run."""

    aircraft: Mapping[int, AircraftLog]
    """By system id, ascending."""
    files: tuple[Path, ...]
    """The .tlog files read."""
    damage: tuple[TlogDamage, ...]
    """Unreadable spans of those files (each also logged as a warning)."""
    records: int
    """Records read from all files."""

    @property
    def system_ids(self) -> tuple[int, ...]:
        """System ids that sent telemetry, ascending."""
        return tuple(self.aircraft)


@dataclass
class _Builder:
    """Per-system lists filled while reading; turned into arrays at the end."""

    sources: set[Path] = field(default_factory=set)
    clock_pairs: list[tuple[float, float]] = field(default_factory=list)
    position: list[tuple[float, ...]] = field(default_factory=list)
    attitude: list[tuple[float, ...]] = field(default_factory=list)
    air_data: list[tuple[float, ...]] = field(default_factory=list)
    bank: list[tuple[float, float]] = field(default_factory=list)
    velocity: list[tuple[float, ...]] = field(default_factory=list)
    speed: list[list[float]] = field(default_factory=list)
    """[log time, speed, command id, result]; the result is filled by COMMAND_ACK."""
    modes: list[tuple[float, int, float]] = field(default_factory=list)
    """(log time, mode, log time of the last HEARTBEAT in the mode before)."""
    mode_requests: list[list[float]] = field(default_factory=list)
    """[log time, custom mode, log time of its ACCEPTED ack or -1]."""
    last_heartbeat_s: float = -math.inf
    boot_wraps: int = 0
    last_boot_ms: int | None = None

    def boot_s(self, time_boot_ms: int) -> float:
        # time_boot_ms is a uint32 that wraps after 49.7 days.
        if self.last_boot_ms is not None and time_boot_ms < self.last_boot_ms - 2**31:
            self.boot_wraps += 1
        self.last_boot_ms = time_boot_ms
        return units.ms_to_s(time_boot_ms + self.boot_wraps * _MS_PER_UINT32)


def _is_autopilot_heartbeat(message: mavlink.MAVLink_heartbeat_message) -> bool:
    return bool(
        message.type != mavlink.MAV_TYPE_GCS and message.autopilot != mavlink.MAV_AUTOPILOT_INVALID
    )


def _command_speed(message: mavlink.MAVLink_message) -> float | None:
    """Airspeed (m/s) a speed command asks for; None if it asks for none."""
    if message.command == MAV_CMD_GUIDED_CHANGE_SPEED:
        return float(message.param2)
    if float(message.param1) in _AIRSPEED_SPEED_TYPES and float(message.param2) > 0:
        return float(message.param2)
    return None


def _read_file(
    path: Path, builders: dict[int, _Builder], strict: bool
) -> tuple[int, tuple[TlogDamage, ...]]:
    scan = scan_tlog(path)
    if strict and scan.damage:
        raise scan.damage[0].error()
    parser = mavlink.MAVLink(None)
    autopilots: set[int] = set()

    def builder(system_id: int) -> _Builder:
        b = builders.setdefault(system_id, _Builder())
        b.sources.add(path)
        return b

    for record in scan.records:
        try:
            message = parser.decode(bytearray(record.packet))
        except mavlink.MAVError as exc:  # framing and CRC held, so the payload is odd
            logger.warning("%s: byte %d: undecodable packet: %s", path, record.offset_bytes, exc)
            continue
        if isinstance(message, mavlink.MAVLink_unknown):
            continue
        log_s = units.us_to_s(record.timestamp_us)
        source = message.get_srcSystem()
        kind = message.get_msgId()
        if kind == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            b = builder(source)
            boot = b.boot_s(message.time_boot_ms)
            b.clock_pairs.append((log_s, boot))
            fix = decode_global_position(message)
            b.position.append(
                (
                    boot,
                    fix.latitude_rad,
                    fix.longitude_rad,
                    fix.altitude_msl_m,
                    fix.relative_altitude_m,
                    fix.velocity_north_m_s,
                    fix.velocity_east_m_s,
                    fix.velocity_down_m_s,
                    fix.heading_rad,
                )
            )
            autopilots.add(source)
        elif kind == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            b = builder(source)
            boot = b.boot_s(message.time_boot_ms)
            b.clock_pairs.append((log_s, boot))
            b.attitude.append((boot, message.roll, message.pitch, message.yaw, message.yawspeed))
            autopilots.add(source)
        elif kind == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            builder(source).air_data.append(
                (log_s, message.airspeed, message.groundspeed, message.climb)
            )
        elif kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            if _is_autopilot_heartbeat(message):
                b = builder(source)
                autopilots.add(source)
                if not b.modes or b.modes[-1][1] != message.custom_mode:
                    b.modes.append((log_s, int(message.custom_mode), b.last_heartbeat_s))
                b.last_heartbeat_s = log_s
        elif kind == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            if (
                message.command in _MODE_COMMAND_IDS
                and message.result == mavlink.MAV_RESULT_ACCEPTED
                and source in builders
            ):
                for request in builders[source].mode_requests:
                    if request[2] < 0 and request[0] <= log_s:
                        request[2] = log_s
                        break
            if message.command in SPEED_COMMAND_IDS and source in builders:
                for pending in builders[source].speed:
                    if pending[2] == message.command and pending[3] < 0 and pending[0] <= log_s:
                        pending[3] = float(message.result)
                        break
        elif kind in (
            mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT,
            mavlink.MAVLINK_MSG_ID_SET_MODE,
        ):
            _add_command(message, log_s, source, autopilots, builder)
    return len(scan.records), scan.damage


def _add_command(
    message: mavlink.MAVLink_message,
    log_s: float,
    source: int,
    autopilots: set[int],
    builder: Callable[[int], _Builder],
) -> None:
    target = int(message.target_system)
    # SET_MODE has no target component: it is addressed to the system's autopilot.
    own_component = getattr(message, "target_component", mavlink.MAV_COMP_ID_AUTOPILOT1)
    if target == source and message.get_srcComponent() == int(own_component):
        # Sent by the very component it addresses: not a command the autopilot received. A
        # companion computer shares the autopilot's system id with its own component (the
        # guidance node is 191, MAV_COMP_ID_ONBOARD_COMPUTER): its commands count.
        return
    targets = sorted(autopilots) if target == 0 else [target]
    kind = message.get_msgId()
    for system_id in targets:
        b = builder(system_id)
        if kind == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            # As the autopilot reads it: roll is forced when the attitude or the roll rate
            # is used, and the bank is the quaternion's roll either way.
            mask = message.type_mask
            attitude_used = not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
            roll_rate_used = not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            if not (attitude_used or roll_rate_used):
                continue
            q = [float(v) for v in message.q]
            norm = math.sqrt(sum(v * v for v in q))
            if not 0.9 <= norm <= 1.1:
                continue
            w, x, y, z = (v / norm for v in q)
            roll_rad, _, _ = units.quaternion_to_euler_rad((w, x, y, z))
            b.bank.append((log_s, roll_rad))
        elif kind == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            mask = message.type_mask
            if message.coordinate_frame in LOCAL_FRAMES and is_velocity_yaw_rate_mask(mask):
                b.velocity.append((log_s, message.vx, message.vy, message.vz, message.yaw_rate))
        elif kind == mavlink.MAVLINK_MSG_ID_SET_MODE:
            b.mode_requests.append([log_s, float(message.custom_mode), -1.0])
        elif message.command == mavlink.MAV_CMD_DO_SET_MODE:
            b.mode_requests.append([log_s, float(message.param2), -1.0])
        elif message.command in SPEED_COMMAND_IDS:
            speed = _command_speed(message)
            if speed is not None:
                b.speed.append([log_s, speed, float(message.command), -1.0])


def _unique_times(rows: FloatArray) -> FloatArray:
    """Rows sorted by time (column 0) with one row per time: the same message logged twice
    (requested on two links, or repeated) would make time derivatives infinite."""
    _, first = np.unique(rows[:, 0], return_index=True)
    return rows[first]


def _mode_change_log_s(b: _Builder, k: int) -> float:
    """Log time of mode change ``k``: its accepted command's ack if one came in time."""
    heartbeat_s, mode, before_s = b.modes[k]
    acks = [
        ack_s
        for _, requested, ack_s in b.mode_requests
        if requested == mode and before_s < ack_s <= heartbeat_s
    ]
    return max(acks) if acks and k > 0 else heartbeat_s


def _build(system_id: int, b: _Builder) -> AircraftLog:
    pairs = np.array(sorted(b.clock_pairs), dtype=float).reshape(-1, 2)
    clock = ClockMap(_array(pairs[:, 0]), _array(pairs[:, 0] - pairs[:, 1]))

    def on_boot(rows: Sequence[Sequence[float]], width: int) -> FloatArray:
        table = np.array(rows, dtype=float).reshape(-1, width)
        if table.shape[0]:
            table[:, 0] = clock.to_boot_s(table[:, 0])
        return table

    position = _unique_times(np.array(sorted(b.position), dtype=float).reshape(-1, 9))
    attitude = _unique_times(np.array(sorted(b.attitude), dtype=float).reshape(-1, 5))
    air = on_boot(b.air_data, 4)
    bank = on_boot(b.bank, 2)
    velocity = on_boot(b.velocity, 5)
    speed = on_boot(b.speed, 4)
    changes = [(_mode_change_log_s(b, k), float(m)) for k, (_, m, _) in enumerate(b.modes)]
    modes = on_boot(changes, 2)
    return AircraftLog(
        system_id=system_id,
        clock=clock,
        position=PositionTrack(
            _array(position[:, 0]),
            _array(position[:, 1]),
            _array(position[:, 2]),
            _array(position[:, 3]),
            _array(position[:, 4]),
            _array(position[:, 5:8], 3),
            _array(position[:, 8]),
        ),
        attitude=AttitudeTrack(*(_array(attitude[:, k]) for k in range(5))),
        air_data=AirDataTrack(*(_array(air[:, k]) for k in range(4))),
        bank_commands=BankCommands(_array(bank[:, 0]), _array(bank[:, 1])),
        velocity_commands=VelocityCommands(
            _array(velocity[:, 0]), _array(velocity[:, 1:4], 3), _array(velocity[:, 4])
        ),
        speed_commands=SpeedCommands(
            _array(speed[:, 0]),
            _array(speed[:, 1]),
            speed[:, 2].astype(np.int64),
            speed[:, 3].astype(np.int64),
        ),
        modes=ModeChanges(_array(modes[:, 0]), modes[:, 1].astype(np.int64)),
        sources=tuple(sorted(b.sources)),
    )


def decode_flight_log(paths: Iterable[Path], strict: bool = False) -> FlightLog:
    """Decode the .tlog files of a run (one per link, any order) by system id.

    ``strict``: raise :class:`~mavlink_bridge.wire.tlog.TlogFormatError` (file and byte offset)
    at the first damaged span; otherwise damaged spans are skipped, logged as warnings and
    listed in :attr:`FlightLog.damage`. Raises :class:`FlightLogError` when no file holds
    telemetry of any autopilot.
    """
    files = tuple(paths)
    if not files:
        raise FlightLogError("no .tlog files given")
    builders: dict[int, _Builder] = {}
    damage: list[TlogDamage] = []
    records = 0
    for path in files:
        try:
            count, spans = _read_file(path, builders, strict)
        except OSError as exc:
            raise FlightLogError(f"{path}: cannot read: {exc.strerror or exc}") from exc
        records += count
        damage.extend(spans)
    aircraft = {
        system_id: _build(system_id, b)
        for system_id, b in sorted(builders.items())
        if b.clock_pairs
    }
    if not aircraft:
        raise FlightLogError(
            "no GLOBAL_POSITION_INT or ATTITUDE telemetry in " + ", ".join(str(p) for p in files)
        )
    logger.info(
        "%d records from %d files: system ids %s%s",
        records,
        len(files),
        ", ".join(str(s) for s in aircraft),
        f"; {len(damage)} damaged spans" if damage else "",
    )
    return FlightLog(aircraft, files, tuple(damage), records)

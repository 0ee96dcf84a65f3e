"""Flight logs: the .tlog files of a run decoded into per-aircraft arrays.

A run leaves one .tlog per aircraft link (the SITL endpoint logs everything it sent and
everything it received that framed and passed its CRC; a ground station's log of a real
flight holds the same). :func:`decode_flight_log` reads them tolerantly (damaged spans are
skipped and reported, see :mod:`mavlink_bridge.wire.tlog`) and sorts the messages by system id:

- telemetry, attributed to the system that sent it: GLOBAL_POSITION_INT (position, NED
  velocity, heading), ATTITUDE (roll, pitch, yaw, body yaw rate), VFR_HUD (airspeed,
  ground speed, climb rate), HEARTBEAT (mode and system state changes), COMMAND_ACK
  (command results);
- commands, attributed to the system they target: SET_ATTITUDE_TARGET with roll forced
  (the bank), SET_POSITION_TARGET_LOCAL_NED velocity + yaw rate, and the speed commands
  COMMAND_LONG/COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED and MAV_CMD_DO_CHANGE_SPEED.

Every array is on the autopilot's own clock, ``time_s`` = time_boot_ms / 1000 (the
clock a sped-up simulator runs fast; the tlog stamps are whatever clock the logging program
read, the wall clock for a guidance node). Messages without a boot time (VFR_HUD,
HEARTBEAT, the commands) are placed on it through their tlog stamps, by a fit of boot time
against tlog time over the (tlog stamp, time_boot_ms) pairs of the ATTITUDE and
GLOBAL_POSITION_INT records of the same file and boot (:func:`fit_clock`): continuous and
piecewise linear (a rate and an offset per :data:`CLOCK_KNOT_SPACING_S` of tlog time, as a
sped-up simulator's rate drifts with the machine's load), least squares with the pairs
that reception jitter delayed most rejected, and extrapolated at the fitted rate beyond
the first and last pair (:class:`ClockMap`). A stamp is when a packet was received, not
when it was sent, so no single pair is trusted: a node stamping with the wall clock
against a simulator at 3x turns 50 ms of jitter into 0.15 s of autopilot time. Several
files of one aircraft are merged in the order of its clock, a reboot (the boot clock going
back) starting a new boot that follows the old one (:func:`decode_flight_log`). The tlog
clock is common to every aircraft of a run and is what aligns them
(:attr:`AircraftLog.clock`: per boot, one fit over every file whose stamps agree with
those of the file holding most of its telemetry, so that it holds wherever any of them
reached).

Frames: positions are geodetic (radians, altitude above mean sea level), velocities NED,
heading and yaw compass (NED yaw, clockwise from north), turn rates positive clockwise.
Turn to ENU with :mod:`guidance.frames` (:meth:`PositionTrack.enu_m`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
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
from mavlink_bridge.wire.codec import decode_packet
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
REBOOT_BACKSTEP_S = 1.0
"""time_boot_ms going back by more than this within one file is a reboot of the autopilot
(less is reordering on the link)."""
SAME_BOOT_TOLERANCE_S = 5.0
"""Of two files that share no telemetry packet, the later one's first boot time may lie
this far behind the boot time the earlier one had reached at its first stamp and still be
the same boot (their programs' clocks differ a little); further back, it is a new boot."""
CLOCK_KNOT_SPACING_S = 10.0
"""Tlog time between the knots of a clock fit, s: each span gets its own rate (hundreds of
pairs at telemetry rates, enough to average reception jitter out; short enough to follow a
simulator's speed-up drifting with the machine's load: ArduPlane SITL at 3x on a loaded
machine drifted 0.2 s of boot time from a 30 s fit, and a 10 s fit agreed with an
independent recorder)."""
CLOCK_OUTLIER_SIGMAS = 4.0
"""Pairs further from a clock fit than this many robust standard deviations (1.4826 MAD)
of its residuals are dropped and the fit repeated: packets held up on the link."""
CLOCK_RESIDUAL_FLOOR_S = 0.002
"""The smallest residual (s of boot time) ever called an outlier: time_boot_ms counts
whole milliseconds, and exact stamps (a simulator's own log) leave residuals near zero."""
CLOCK_AGREEMENT_S = 1.0
"""A file's pairs of one boot join the boot's clock fit when, where they overlap it, they
lie this close (median, s of boot time) to it: the file was stamped on the same clock.
Two programs' clocks (simulated time, the wall clock) differ by far more."""
_CLOCK_SMOOTHING = 1e-6
"""Weight of the second differences of the knot values against the data (per pair): it
decides only spans without pairs (a gap in the log), which it bridges linearly."""
_CLOCK_FIT_ROUNDS = 4
DUPLICATE_WINDOW_S = 1.0
"""The same packet bytes of one aircraft in two files within this much autopilot time are
one packet logged twice (by both ends of a link); a packet's sequence number makes a
repeat of the same bytes by a sender impossible sooner."""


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
    """The autopilot's (merged) boot clock against a tlog's clock: piecewise linear through
    knots, extended beyond the first and last at the rate of the span next to it."""

    log_time_s: FloatArray
    """(k,) tlog times of the knots, s (after the log's epoch), increasing."""
    offset_s: FloatArray
    """(k,) tlog time minus autopilot time at the knots, s."""

    @property
    def boot_time_s(self) -> FloatArray:
        """(k,) autopilot time at the knots, s."""
        return np.asarray(self.log_time_s - self.offset_s)

    @property
    def rate(self) -> FloatArray:
        """(max(k - 1, 1),) autopilot seconds per tlog second of each span (1 for a single
        knot: nothing says otherwise)."""
        if self.log_time_s.size < 2:
            return np.ones(1)
        return np.asarray(np.diff(self.boot_time_s) / np.diff(self.log_time_s))

    def to_boot_s(self, log_time_s: Iterable[float] | FloatArray) -> FloatArray:
        """Boot time (s) of tlog times (s)."""
        return _piecewise(np.asarray(log_time_s, dtype=float), self.log_time_s, self.boot_time_s)

    def to_log_s(self, boot_time_s: Iterable[float] | FloatArray) -> FloatArray:
        """Tlog time, s, of boot times (s): the inverse of :meth:`to_boot_s`."""
        return _piecewise(np.asarray(boot_time_s, dtype=float), self.boot_time_s, self.log_time_s)


def _piecewise(x: FloatArray, xp: FloatArray, fp: FloatArray) -> FloatArray:
    """Linear interpolation through (xp, fp), extrapolated along the first and last span
    (offset held, rate 1, with a single point; NaN with none)."""
    if xp.size == 0:
        return np.full(x.shape, np.nan)
    if xp.size == 1:
        return np.asarray(x + (fp[0] - xp[0]))
    out = np.interp(x, xp, fp)
    before, after = x < xp[0], x > xp[-1]
    first_rate = (fp[1] - fp[0]) / (xp[1] - xp[0])
    last_rate = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    out = np.where(before, fp[0] + first_rate * (x - xp[0]), out)
    out = np.where(after, fp[-1] + last_rate * (x - xp[-1]), out)
    return np.asarray(out)


def fit_clock(
    log_time_s: ArrayLike, boot_time_s: ArrayLike, knot_spacing_s: float = CLOCK_KNOT_SPACING_S
) -> ClockMap:
    """Fit boot time against tlog time, robustly (see the module docstring).

    ``log_time_s``, ``boot_time_s``: (k,) the pairs, s. Knots every ``knot_spacing_s`` of
    tlog time from the first pair to the last (their number rounded up, evenly spread);
    each value is a weighted least-squares fit through the hat functions of the knots,
    after up to :data:`_CLOCK_FIT_ROUNDS` rounds dropping pairs further than
    :data:`CLOCK_OUTLIER_SIGMAS` robust deviations (at least
    :data:`CLOCK_RESIDUAL_FLOOR_S`) from the previous fit.
    """
    t = np.asarray(log_time_s, dtype=float).reshape(-1)
    b = np.asarray(boot_time_s, dtype=float).reshape(-1)
    if t.shape != b.shape:
        raise ValueError(f"clock pairs: {t.size} tlog times but {b.size} boot times")
    if t.size == 0:
        return ClockMap(_array([]), _array([]))
    start, end = float(t.min()), float(t.max())
    if t.size < 2 or end - start <= 0.0:
        return ClockMap(_array([start]), _array([start - float(np.median(b))]))
    spans = max(1, math.ceil((end - start) / knot_spacing_s))
    knots = np.linspace(start, end, spans + 1)
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, spans - 1)
    w = (t - knots[j]) / (knots[j + 1] - knots[j])
    # Second differences of the knot values, weighted to decide only what the data leave open.
    d2 = np.zeros((max(spans - 1, 0), spans + 1))
    for k in range(spans - 1):
        d2[k, k : k + 3] = (1.0, -2.0, 1.0)
    keep = np.ones(t.size, dtype=bool)
    values = np.zeros(spans + 1)
    for _ in range(_CLOCK_FIT_ROUNDS):
        normal = _CLOCK_SMOOTHING * keep.sum() * (d2.T @ d2)
        rhs = np.zeros(spans + 1)
        jk, wk, bk = j[keep], w[keep], b[keep]
        np.add.at(normal, (jk, jk), (1.0 - wk) ** 2)
        np.add.at(normal, (jk + 1, jk + 1), wk**2)
        np.add.at(normal, (jk, jk + 1), wk * (1.0 - wk))
        np.add.at(normal, (jk + 1, jk), wk * (1.0 - wk))
        np.add.at(rhs, jk, (1.0 - wk) * bk)
        np.add.at(rhs, jk + 1, wk * bk)
        values = np.linalg.lstsq(normal, rhs, rcond=None)[0]
        residual = b - (values[j] * (1.0 - w) + values[j + 1] * w)
        centre = float(np.median(residual[keep]))
        spread = 1.4826 * float(np.median(np.abs(residual[keep] - centre)))
        limit = max(CLOCK_OUTLIER_SIGMAS * spread, CLOCK_RESIDUAL_FLOOR_S)
        inliers = np.abs(residual - centre) <= limit
        if np.array_equal(inliers, keep) or inliers.sum() < 2:
            break
        keep = inliers
    return ClockMap(_array(knots), _array(knots - values))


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
class SystemStates:
    """The autopilot's state (HEARTBEAT system_status) each time it changed, first included."""

    time_s: FloatArray
    """(k,) boot time of the first HEARTBEAT in the new state, s."""
    system_status: IntArray
    """(k,) MAV_STATE (4 ACTIVE, 5 CRITICAL: a failsafe is in force)."""

    def critical(self, times_s: FloatArray) -> NDArray[np.bool_]:
        """(T,) whether the state in force at each of ``times_s`` is MAV_STATE_CRITICAL
        (False before the first HEARTBEAT)."""
        t = np.asarray(times_s, dtype=float)
        if self.time_s.size == 0:
            return np.zeros(t.shape, dtype=bool)
        k = np.searchsorted(self.time_s, t, side="right") - 1
        in_force = self.system_status[np.clip(k, 0, None)]
        return np.asarray((k >= 0) & (in_force == mavlink.MAV_STATE_CRITICAL))


@dataclass(frozen=True, eq=False)
class AircraftLog:
    """Everything the logs hold about one system id."""

    system_id: int
    """MAVLink system id (agent index + 1 in this project)."""
    clock: ClockMap
    """The merged autopilot clock (``time_s`` of every track) against the tlog clock of
    the log that holds most of each boot's telemetry, fitted over every log on that clock
    and extrapolated at the fitted rate (:meth:`_Session.clock`)."""
    position: PositionTrack
    attitude: AttitudeTrack
    air_data: AirDataTrack
    bank_commands: BankCommands
    velocity_commands: VelocityCommands
    speed_commands: SpeedCommands
    modes: ModeChanges
    states: SystemStates
    sources: tuple[Path, ...]
    """The .tlog files the system's messages came from."""
    boots: int = 1
    """Boots of the autopilot seen (a reboot adds one)."""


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
    duplicates: int = 0
    """Packets found in two logs of one link, used once."""
    log_epoch_unix_s: float = 0.0
    """The Unix time (a whole second) that tlog times in this log count from, s."""

    @property
    def system_ids(self) -> tuple[int, ...]:
        """System ids that sent telemetry, ascending."""
        return tuple(self.aircraft)


@dataclass(frozen=True)
class _Record:
    """One decoded record of one file."""

    file_index: int
    index: int
    """Position among the file's decoded records."""
    log_s: float
    """Tlog stamp, s (the clock of the program that wrote this file)."""
    message: mavlink.MAVLink_message
    packet: bytes


@dataclass
class _Segment:
    """One boot of one autopilot as one file saw it: its (tlog stamp, boot time) pairs."""

    file_index: int
    system_id: int
    log_s: list[float] = field(default_factory=list)
    boot_s: list[float] = field(default_factory=list)
    packets: set[bytes] = field(default_factory=set)
    """Bytes of its boot-timed telemetry: a packet in two files is the same boot in both."""
    session: int = -1
    """Index of the boot (over every file) this segment belongs to."""
    _clock: ClockMap | None = None

    def clock(self) -> ClockMap:
        """This file's tlog clock against this boot's clock (:func:`fit_clock`)."""
        if self._clock is None:
            self._clock = fit_clock(self.log_s, self.boot_s)
        return self._clock


@dataclass
class _Session:
    """One boot of one autopilot over every file, placed on the merged time axis."""

    segments: list[_Segment] = field(default_factory=list)
    base_s: float = 0.0
    """Merged time of boot time 0 of this boot, s."""

    @property
    def reference(self) -> _Segment:
        """The segment with the most pairs: the tlog clock this boot is aligned by."""
        return max(self.segments, key=lambda g: len(g.log_s))

    def clock(self) -> ClockMap:
        """This boot's boot clock against the reference segment's tlog clock, fitted over
        the pairs of every segment stamped on that clock (:data:`CLOCK_AGREEMENT_S`): one
        node's log may end (the node stopped) while another's, holding the same aircraft's
        telemetry as a neighbour's, goes on."""
        ref = self.reference
        pooled = [ref]
        fit = ref.clock()
        waiting = [g for g in self.segments if g is not ref]
        while waiting:
            start = min(g.log_s[0] for g in pooled)
            end = max(g.log_s[-1] for g in pooled)
            for g in waiting:
                t, b = np.asarray(g.log_s), np.asarray(g.boot_s)
                inside = (t >= start) & (t <= end)
                if inside.sum() < 2:
                    continue
                residual = b[inside] - fit.to_boot_s(t[inside])
                if float(np.median(np.abs(residual))) <= CLOCK_AGREEMENT_S:
                    break
            else:
                break
            pooled.append(g)
            waiting.remove(g)
            fit = fit_clock(
                np.concatenate([h.log_s for h in pooled]),
                np.concatenate([h.boot_s for h in pooled]),
            )
        return fit

    @property
    def first_boot_s(self) -> float:
        return min(g.boot_s[0] for g in self.segments)

    @property
    def last_boot_s(self) -> float:
        return max(g.boot_s[-1] for g in self.segments)


class _Timeline:
    """Places every record of one autopilot on its merged clock (see :func:`decode_flight_log`)."""

    def __init__(self, system_id: int, segments: list[_Segment]) -> None:
        self.system_id = system_id
        self.by_file: dict[int, list[_Segment]] = {}
        for g in segments:
            self.by_file.setdefault(g.file_index, []).append(g)
        self.sessions = self._sessions(segments)

    @staticmethod
    def _sessions(segments: list[_Segment]) -> list[_Session]:
        # Segments that share a packet saw the same boot, whatever clocks stamped them.
        groups: list[_Session] = []
        for g in segments:
            joined = [
                s for s in groups if any(not g.packets.isdisjoint(h.packets) for h in s.segments)
            ]
            merged = _Session([g])
            for s in joined:
                merged.segments.extend(s.segments)
                groups.remove(s)
            groups.append(merged)
        # Others (a restarted node's logs) follow in tlog order: the same boot if the
        # boot clock went on, a new one if it started again.
        groups.sort(key=lambda s: s.reference.log_s[0])
        sessions: list[_Session] = []
        for group in groups:
            if sessions:
                current = sessions[-1]
                first = group.reference
                reached_s = float(current.reference.clock().to_boot_s([first.log_s[0]])[0])
                reached_s = min(reached_s, current.last_boot_s)
                if group.first_boot_s >= reached_s - SAME_BOOT_TOLERANCE_S:
                    current.segments.extend(group.segments)
                    continue
            sessions.append(group)
        for k, session in enumerate(sessions):
            for g in session.segments:
                g.session = k
        for k in range(1, len(sessions)):
            before, after = sessions[k - 1], sessions[k]
            gap_s = max(0.0, after.reference.log_s[0] - before.reference.log_s[-1])
            end_s = before.base_s + before.last_boot_s
            after.base_s = end_s + gap_s - after.first_boot_s
        return sessions

    def time_s(self, segment: _Segment, boot_s: float) -> float:
        """Merged time of a boot time of ``segment``'s boot."""
        return self.sessions[segment.session].base_s + boot_s

    def time_of_stamp_s(self, file_index: int, log_s: float) -> float | None:
        """Merged time of a record without a boot time, by its file's tlog stamp."""
        segments = self.by_file.get(file_index)
        if not segments:
            return None
        starts = [g.log_s[0] for g in segments]
        k = max(0, int(np.searchsorted(starts, log_s, side="right")) - 1)
        g = segments[k]
        return self.time_s(g, float(g.clock().to_boot_s([log_s])[0]))

    def clock(self) -> ClockMap:
        """The tlog clock against the merged clock: each boot's fit over the files stamped
        on its reference segment's clock (:meth:`_Session.clock`), one after the other."""
        log_s: list[FloatArray] = []
        time_s: list[FloatArray] = []
        for session in self.sessions:
            fit = session.clock()
            log_s.append(fit.log_time_s)
            time_s.append(session.base_s + fit.boot_time_s)
        t, b = np.concatenate(log_s), np.concatenate(time_s)
        order = np.argsort(t, kind="stable")
        t, b = t[order], b[order]
        distinct = np.concatenate([[True], np.diff(t) > 0])
        return ClockMap(_array(t[distinct]), _array(t[distinct] - b[distinct]))


def _decode_file(
    path: Path, file_index: int, strict: bool, epoch_us: list[int]
) -> tuple[list[_Record], int, tuple[TlogDamage, ...]]:
    """The records of one file, their tlog stamps in seconds after ``epoch_us[0]`` (set
    from the first record of the first file when empty)."""
    scan = scan_tlog(path)
    if strict and scan.damage:
        raise scan.damage[0].error()
    parser = mavlink.MAVLink(None)
    out: list[_Record] = []
    for record in scan.records:
        try:
            message = decode_packet(parser, record.packet)
        except mavlink.MAVError as exc:  # framing and CRC held, so the payload is odd
            logger.warning("%s: byte %d: undecodable packet: %s", path, record.offset_bytes, exc)
            continue
        if isinstance(message, mavlink.MAVLink_unknown):
            continue
        if not epoch_us:
            epoch_us.append(record.timestamp_us - record.timestamp_us % 1_000_000)
        # Integers first: seconds since a whole-second epoch keep every stamp's
        # microseconds, and two runs whose logs start at different Unix times compute the
        # same times to the bit.
        log_s = units.us_to_s(record.timestamp_us - epoch_us[0])
        out.append(_Record(file_index, len(out), log_s, message, record.packet))
    return out, len(scan.records), scan.damage


_BOOT_TIMED_IDS = frozenset(
    {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE}
)
_COMMAND_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT,
        mavlink.MAVLINK_MSG_ID_SET_MODE,
    }
)


def _segments(records: list[_Record]) -> tuple[list[_Segment], dict[int, tuple[_Segment, float]]]:
    """Split one file's boot-timed telemetry by system and boot.

    Returns the segments and, per record index, its segment and boot time (s).
    """
    segments: list[_Segment] = []
    current: dict[int, _Segment] = {}
    last_ms: dict[int, int] = {}
    wraps: dict[int, int] = {}
    placed: dict[int, tuple[_Segment, float]] = {}
    for r in records:
        if r.message.get_msgId() not in _BOOT_TIMED_IDS:
            continue
        system_id = r.message.get_srcSystem()
        boot_ms = int(r.message.time_boot_ms)
        before = last_ms.get(system_id)
        if before is not None and boot_ms < before - 2**31:
            wraps[system_id] = wraps.get(system_id, 0) + 1  # the uint32 wraps after 49.7 days
        elif before is not None and boot_ms < before - units.s_to_ms(REBOOT_BACKSTEP_S):
            current.pop(system_id)  # the boot clock went back: the autopilot rebooted
            wraps[system_id] = 0
        last_ms[system_id] = boot_ms
        segment = current.get(system_id)
        if segment is None:
            segment = current[system_id] = _Segment(r.file_index, system_id)
            segments.append(segment)
        boot_s = units.ms_to_s(boot_ms + wraps.get(system_id, 0) * _MS_PER_UINT32)
        segment.log_s.append(r.log_s)
        segment.boot_s.append(boot_s)
        segment.packets.add(r.packet)
        placed[r.index] = (segment, boot_s)
    return segments, placed


def _concerns(message: mavlink.MAVLink_message, autopilots: set[int]) -> tuple[int, ...]:
    """System ids whose log a message belongs to: the sender of telemetry and acks, the
    target of a command (every autopilot for target 0); none for anything else."""
    kind = message.get_msgId()
    source = message.get_srcSystem()
    if kind in _BOOT_TIMED_IDS or kind in (
        mavlink.MAVLINK_MSG_ID_VFR_HUD,
        mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
    ):
        return (source,)
    if kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        return (source,) if _is_autopilot_heartbeat(message) else ()
    if kind not in _COMMAND_IDS:
        return ()
    target = int(message.target_system)
    # SET_MODE has no target component: it is addressed to the system's autopilot.
    own_component = getattr(message, "target_component", mavlink.MAV_COMP_ID_AUTOPILOT1)
    if target == source and message.get_srcComponent() == int(own_component):
        # Sent by the very component it addresses: not a command the autopilot received. A
        # companion computer shares the autopilot's system id with its own component (the
        # guidance node is 191, MAV_COMP_ID_ONBOARD_COMPUTER): its commands count.
        return ()
    return tuple(sorted(autopilots)) if target == 0 else (target,)


@dataclass
class _Builder:
    """Per-system lists filled from the merged, time-ordered records; arrays at the end.

    Every time here is on the system's merged autopilot clock (s)."""

    sources: set[Path] = field(default_factory=set)
    position: list[tuple[float, ...]] = field(default_factory=list)
    attitude: list[tuple[float, ...]] = field(default_factory=list)
    air_data: list[tuple[float, ...]] = field(default_factory=list)
    bank: list[tuple[float, float]] = field(default_factory=list)
    velocity: list[tuple[float, ...]] = field(default_factory=list)
    speed: list[list[float]] = field(default_factory=list)
    """[time, speed, command id, result]; the result is filled by COMMAND_ACK."""
    modes: list[tuple[float, int, float]] = field(default_factory=list)
    """(time, mode, time of the last HEARTBEAT in the mode before)."""
    states: list[tuple[float, int]] = field(default_factory=list)
    """(time, system_status) of each HEARTBEAT that changed it."""
    mode_requests: list[list[float]] = field(default_factory=list)
    """[time, custom mode, time of its ACCEPTED ack or -1]."""
    last_heartbeat_s: float = -math.inf

    def add(self, message: mavlink.MAVLink_message, t: float) -> None:
        kind = message.get_msgId()
        if kind == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            fix = decode_global_position(message)
            self.position.append(
                (
                    t,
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
        elif kind == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            self.attitude.append((t, message.roll, message.pitch, message.yaw, message.yawspeed))
        elif kind == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            self.air_data.append((t, message.airspeed, message.groundspeed, message.climb))
        elif kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            if not self.modes or self.modes[-1][1] != message.custom_mode:
                self.modes.append((t, int(message.custom_mode), self.last_heartbeat_s))
            if not self.states or self.states[-1][1] != message.system_status:
                self.states.append((t, int(message.system_status)))
            self.last_heartbeat_s = t
        elif kind == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            self._ack(message, t)
        else:
            self._command(message, t)

    def _ack(self, message: mavlink.MAVLink_message, t: float) -> None:
        if message.command in _MODE_COMMAND_IDS and message.result == mavlink.MAV_RESULT_ACCEPTED:
            for request in self.mode_requests:
                if request[2] < 0 and request[0] <= t:
                    request[2] = t
                    break
        if message.command in SPEED_COMMAND_IDS:
            for pending in self.speed:
                if pending[2] == message.command and pending[3] < 0 and pending[0] <= t:
                    pending[3] = float(message.result)
                    break

    def _command(self, message: mavlink.MAVLink_message, t: float) -> None:
        kind = message.get_msgId()
        if kind == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            # As the autopilot reads it: roll is forced when the attitude or the roll rate
            # is used, and the bank is the quaternion's roll either way.
            mask = message.type_mask
            attitude_used = not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
            roll_rate_used = not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            if not (attitude_used or roll_rate_used):
                return
            q = [float(v) for v in message.q]
            norm = math.sqrt(sum(v * v for v in q))
            if not 0.9 <= norm <= 1.1:
                return
            w, x, y, z = (v / norm for v in q)
            roll_rad, _, _ = units.quaternion_to_euler_rad((w, x, y, z))
            self.bank.append((t, roll_rad))
        elif kind == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            mask = message.type_mask
            if message.coordinate_frame in LOCAL_FRAMES and is_velocity_yaw_rate_mask(mask):
                self.velocity.append((t, message.vx, message.vy, message.vz, message.yaw_rate))
        elif kind == mavlink.MAVLINK_MSG_ID_SET_MODE:
            self.mode_requests.append([t, float(message.custom_mode), -1.0])
        elif message.command == mavlink.MAV_CMD_DO_SET_MODE:
            self.mode_requests.append([t, float(message.param2), -1.0])
        elif message.command in SPEED_COMMAND_IDS:
            speed = _command_speed(message)
            if speed is not None:
                self.speed.append([t, speed, float(message.command), -1.0])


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


def _unique_times(rows: FloatArray) -> FloatArray:
    """Rows sorted by time (column 0) with one row per time: the same message logged twice
    (requested on two links, or repeated) would make time derivatives infinite."""
    _, first = np.unique(rows[:, 0], return_index=True)
    return rows[first]


def _mode_change_time_s(b: _Builder, k: int) -> float:
    """Time of mode change ``k``: its accepted command's ack if one came in time."""
    heartbeat_s, mode, before_s = b.modes[k]
    acks = [
        ack_s
        for _, requested, ack_s in b.mode_requests
        if requested == mode and before_s < ack_s <= heartbeat_s
    ]
    return max(acks) if acks and k > 0 else heartbeat_s


def _build(system_id: int, b: _Builder, timeline: _Timeline) -> AircraftLog:
    def table(rows: Sequence[Sequence[float]], width: int) -> FloatArray:
        return np.array(rows, dtype=float).reshape(-1, width)

    position = _unique_times(table(sorted(b.position), 9))
    attitude = _unique_times(table(sorted(b.attitude), 5))
    air = table(b.air_data, 4)
    bank = table(b.bank, 2)
    velocity = table(b.velocity, 5)
    speed = table(b.speed, 4)
    changes = [(_mode_change_time_s(b, k), float(m)) for k, (_, m, _) in enumerate(b.modes)]
    modes = table(changes, 2)
    states = table(b.states, 2)
    return AircraftLog(
        system_id=system_id,
        clock=timeline.clock(),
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
        states=SystemStates(_array(states[:, 0]), states[:, 1].astype(np.int64)),
        sources=tuple(sorted(b.sources)),
        boots=len(timeline.sessions),
    )


def decode_flight_log(paths: Iterable[Path], strict: bool = False) -> FlightLog:
    """Decode the .tlog files of a run (one or more per link, any order) by system id.

    Each file is put on the autopilot's clock through its own (tlog stamp, time_boot_ms)
    pairs, since two programs logging one link may stamp with different clocks. The
    records of one aircraft from every file are then merged in the order of that clock:
    the logs of a restarted node follow each other, and a packet logged by both ends of
    a link (the same bytes in two files within :data:`DUPLICATE_WINDOW_S`) is used once. The boot
    clock going back by more than :data:`REBOOT_BACKSTEP_S` is a reboot: the new boot's
    records follow the old one's on the merged clock, after the tlog time between them.

    ``strict``: raise :class:`~mavlink_bridge.wire.tlog.TlogFormatError` (file and byte offset)
    at the first damaged span; otherwise damaged spans are skipped, logged as warnings and
    listed in :attr:`FlightLog.damage`. Raises :class:`FlightLogError` when no file holds
    telemetry of any autopilot.
    """
    files = tuple(paths)
    if not files:
        raise FlightLogError("no .tlog files given")
    damage: list[TlogDamage] = []
    records = 0
    decoded: list[list[_Record]] = []
    segments: list[_Segment] = []
    placed: dict[tuple[int, int], tuple[_Segment, float]] = {}
    epoch_us: list[int] = []
    for file_index, path in enumerate(files):
        try:
            file_records, count, spans = _decode_file(path, file_index, strict, epoch_us)
        except OSError as exc:
            raise FlightLogError(f"{path}: cannot read: {exc.strerror or exc}") from exc
        records += count
        damage.extend(spans)
        decoded.append(file_records)
        file_segments, file_placed = _segments(file_records)
        segments.extend(file_segments)
        placed.update(((file_index, k), v) for k, v in file_placed.items())
    timelines = {
        system_id: _Timeline(system_id, [g for g in segments if g.system_id == system_id])
        for system_id in sorted({g.system_id for g in segments})
    }
    if not timelines:
        raise FlightLogError(
            "no GLOBAL_POSITION_INT or ATTITUDE telemetry in " + ", ".join(str(p) for p in files)
        )
    autopilots = set(timelines)
    events: list[tuple[float, int, int, int, _Record]] = []
    for file_records in decoded:
        for r in file_records:
            for system_id in _concerns(r.message, autopilots):
                timeline = timelines.get(system_id)
                if timeline is None:
                    continue
                spot = placed.get((r.file_index, r.index))
                if spot is not None:
                    t = timeline.time_s(*spot)
                else:
                    found = timeline.time_of_stamp_s(r.file_index, r.log_s)
                    if found is None:
                        continue  # no telemetry of this aircraft in the file to time it by
                    t = found
                events.append((t, r.file_index, r.index, system_id, r))
    events.sort(key=lambda e: e[:3])
    builders = {system_id: _Builder() for system_id in timelines}
    last_seen: dict[tuple[int, bytes], tuple[float, int]] = {}
    duplicates = 0
    for t, file_index, _, system_id, r in events:
        key = (system_id, r.packet)
        seen = last_seen.get(key)
        if seen is not None and seen[1] != file_index and t - seen[0] <= DUPLICATE_WINDOW_S:
            duplicates += 1
            continue
        last_seen[key] = (t, file_index)
        b = builders[system_id]
        b.sources.add(files[file_index])
        b.add(r.message, t)
    aircraft = {
        system_id: _build(system_id, b, timelines[system_id])
        for system_id, b in sorted(builders.items())
    }
    for a in aircraft.values():
        if a.boots > 1:
            logger.warning(
                "system id %d: the autopilot rebooted %d times", a.system_id, a.boots - 1
            )
    logger.info(
        "%d records from %d files: system ids %s%s%s",
        records,
        len(files),
        ", ".join(str(s) for s in aircraft),
        f"; {duplicates} packets logged twice, used once" if duplicates else "",
        f"; {len(damage)} damaged spans" if damage else "",
    )
    epoch_s = units.us_to_s(epoch_us[0]) if epoch_us else 0.0
    return FlightLog(aircraft, files, tuple(damage), records, duplicates, epoch_s)

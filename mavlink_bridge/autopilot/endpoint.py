"""Sans-I/O MAVLink 2 autopilot endpoint for one simulated ArduPlane.

The endpoint is a state machine. It is fed datagrams with the current simulated time
(:meth:`AutopilotEndpoint.receive_datagram`) and time ticks with the aircraft's and the
traffic's state (:meth:`AutopilotEndpoint.tick`); both return the datagrams to send, one
MAVLink packet each. It never reads a clock and never touches a socket. What the aircraft
should hold is read with :meth:`AutopilotEndpoint.command`.

It behaves like ArduPlane in the subset a formation guidance needs (see
``shared/reference/autopilot-interfaces.md``): GUIDED steering by roll-only
SET_ATTITUDE_TARGET and the GUIDED_CHANGE_* commands, plus the direct form of the design,
SET_POSITION_TARGET_LOCAL_NED velocity + yaw rate (ArduPlane itself uses only the altitude
of that message). Results of refused commands are those ArduPlane gives.

Modes: CRUISE (the start mode) holds the ground course, altitude and airspeed it was entered
with; LOITER circles the point where it was entered (WP_LOITER_RAD, clockwise); GUIDED obeys
the steering below, and without steering flies to its GUIDED destination and circles it.
Both circles are flown by one navigation (:mod:`mavlink_bridge.autopilot.loiter`), banking
up to ROLL_LIMIT_DEG as ArduPlane's L1 loiter does.

Commands (COMMAND_LONG and COMMAND_INT alike; a NaN or infinity in a parameter the command
uses is DENIED before anything else, so it never reaches the aircraft):

- COMPONENT_ARM_DISARM: arm ACCEPTED (also when armed); disarm in flight FAILED unless
  forced with param2 = 21196.
- DO_SET_MODE (and the SET_MODE message, acknowledged with command = 11): CRUISE, LOITER,
  GUIDED ACCEPTED; other Plane modes FAILED (not flown here); no custom-mode flag
  UNSUPPORTED. A mode change drops steering and resets the speed target to
  AIRSPEED_CRUISE and the altitude target to the current altitude, as ArduPlane.
- GUIDED_CHANGE_SPEED (43000): outside GUIDED FAILED; param1 != 0 DENIED; speed outside
  AIRSPEED_MIN..AIRSPEED_MAX FAILED (ArduPlane 4.5+); no timeout.
- GUIDED_CHANGE_ALTITUDE (43001): outside GUIDED FAILED; z of 0 or -1 DENIED; frames
  GLOBAL (MSL) and GLOBAL_RELATIVE_ALT (COMMAND_LONG: relative to home); terrain DENIED.
- DO_CHANGE_SPEED: airspeed (param1 0) within limits, any mode; otherwise FAILED.
- GUIDED_CHANGE_HEADING (43002): outside GUIDED FAILED; param1 0 (course) or 1
  (heading), else DENIED; param2 in [0, 360) degrees, else DENIED; param3 the lateral
  acceleration limit (m/s^2), turned into a turn-rate limit param3 / airspeed (with 0 it
  is accepted and does not turn; ArduPlane barely turns). Unlike ArduPlane, whose heading
  hold has no timeout, it is a steering form like the others here: it lapses after 3 s
  unless repeated, so one guidance profile (stream at 1 Hz or more) flies both.
- DO_REPOSITION (192), as ArduPlane, only as COMMAND_INT (as COMMAND_LONG UNSUPPORTED):
  x, y the point (degE7), z its altitude in the command's frame (GLOBAL: MSL,
  GLOBAL_RELATIVE_ALT: above home; terrain frames DENIED, no terrain here), param3 the
  loiter radius (kept when not > 0), param4 the direction (0 or NaN clockwise, else
  anticlockwise; NaN in param3 and param4 is allowed, as ArduPlane does). In GUIDED it
  moves the GUIDED destination and the altitude target, without a mode change: a forced
  roll and the speed target stay (ArduPlane's set_mode(GUIDED) returns early when already
  in GUIDED), a GUIDED_CHANGE_HEADING hold is cancelled. Outside GUIDED FAILED unless
  param2 has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, which engages GUIDED first. Position
  0, 0 or outside the globe DENIED.
- SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE (unknown id FAILED),
  REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION. Anything else UNSUPPORTED.

MISSION_ITEM_INT with current = 2 (a "guided mode" waypoint, not a mission upload): in
GUIDED the point becomes the GUIDED destination (x, y degE7, z in its frame; the loiter
radius stays), MISSION_ACK ACCEPTED; outside GUIDED MAV_MISSION_ERROR. current = 3 moves
the altitude target only (any mode). Other MISSION_ITEM_INTs: MAV_MISSION_ERROR (no upload
in progress).

Steering messages (acted on in GUIDED only; elsewhere ignored silently and counted):

- SET_ATTITUDE_TARGET forcing roll (type_mask 198, or any mask using the quaternion):
  the quaternion's roll, clamped to ROLL_LIMIT_DEG, is the bank target for 3 s. Pitch,
  yaw and thrust overrides are not passed on (the vehicle interface has none).
- SET_POSITION_TARGET_LOCAL_NED with only velocity and yaw rate used (type_mask 1479):
  |velocity| is the airspeed target (outside AIRSPEED_MIN..AIRSPEED_MAX the message is
  dropped and counted), yaw_rate, clamped to the airframe's turn-rate limit, is the
  turn-rate target for 3 s. With z used instead, z moves the altitude target (ArduPlane).
- No steering in GUIDED (3 s after the last message, or since GUIDED was engaged): as
  ArduPlane, the aircraft flies to its GUIDED destination and circles it at the last
  commanded airspeed and the altitude target, banking up to ROLL_LIMIT_DEG. The
  destination is the point where GUIDED was engaged unless DO_REPOSITION or
  MISSION_ITEM_INT (current = 2) moved it since. After 3 s without steering it also says
  so in a STATUSTEXT and reports MAV_STATE_CRITICAL (ArduPlane does neither), until
  steering returns.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance import frames
from mavlink_bridge.autopilot.adsb import AdsbConfig, AdsbTraffic, Traffic
from mavlink_bridge.autopilot.loiter import LoiterTarget, loiter_bank_rad
from mavlink_bridge.autopilot.params import ParameterError, plane_parameters
from mavlink_bridge.autopilot.streams import (
    DATA_STREAM_GROUPS,
    DEFAULT_MESSAGE_RATE_HZ,
    DEFAULT_STREAM_RATE_HZ,
    STREAMABLE_MESSAGE_IDS,
    TELEMETRY_MESSAGE_IDS,
    StreamScheduler,
)
from mavlink_bridge.autopilot.vehicle import AutopilotCommand, VehicleState
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.ardupilot import (
    LOCAL_FRAMES,
    MAV_CMD_GUIDED_CHANGE_ALTITUDE,
    MAV_CMD_GUIDED_CHANGE_HEADING,
    MAV_CMD_GUIDED_CHANGE_SPEED,
    is_velocity_yaw_rate_mask,
)
from mavlink_bridge.wire.codec import frame_payload, pack_message
from mavlink_bridge.wire.framing import DropReason, decode_datagram
from mavlink_bridge.wire.messages import FirmwareVersion, encode_flight_sw_version
from mavlink_bridge.wire.modes import IMPLEMENTED_MODES, PlaneMode
from mavlink_bridge.wire.signing import (
    UNSIGNED_ALLOWED_MESSAGE_IDS,
    SignatureVerifier,
    SigningConfig,
)

logger = logging.getLogger(__name__)


GUIDED_STEERING_TIMEOUT_S = 3.0
"""ArduPlane drops a forced axis 3000 ms after the last SET_ATTITUDE_TARGET."""
FORCE_DISARM_MAGIC = 21196.0
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm in flight."""
HEARTBEAT_INTERVAL_S = 1.0
ARDUPILOT_VERSION = (4, 5, 7)
"""flight_sw_version reported in AUTOPILOT_VERSION (the ArduPlane release imitated)."""
HEADING_HOLD_GAIN_1_S = 0.8
"""Turn rate per radian of heading error in GUIDED_CHANGE_HEADING, 1/s."""
CRUISE_COURSE_GAIN_1_S = 0.5
"""Turn rate per radian of course error in CRUISE (which locks the ground course), 1/s."""
CRUISE_TURN_RATE_STEP_RAD_S = 5e-4
"""CRUISE's turn-rate command is rounded to this step (a 0.06 deg course error), so that
the command stays the same from tick to tick in steady air and is not sent down anew."""
ADSB_VEHICLE_ID = mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE
_SANE_ALTITUDE_MSL_M = (-500.0, 20_000.0)
_MSL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})
_RELATIVE_FRAMES = frozenset(
    {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
)
_SANE_YAW_RATE_RAD_S = 2.0 * math.pi
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


class EndpointConfigError(MavlinkBridgeError, ValueError):
    """An endpoint configuration value is out of range."""


@dataclass(frozen=True)
class EndpointConfig:
    """Identity and behaviour of one simulated autopilot."""

    system_id: int
    """MAVLink system id (agent index + 1)."""
    v_min_m_s: float
    """Airframe's lowest airspeed, m/s (bounds AIRSPEED_MIN)."""
    v_max_m_s: float
    """Airframe's highest airspeed, m/s (bounds AIRSPEED_MAX)."""
    omega_max_rad_s: float
    """Airframe's largest turn rate, rad/s (yaw-rate commands are clamped to it)."""
    bank_limit_rad: float
    """Airframe's largest bank, rad (bounds ROLL_LIMIT_DEG)."""
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    """MAVLink component id of the autopilot (1)."""
    start_mode: PlaneMode = PlaneMode.CRUISE
    """Mode at start; CRUISE holds the start heading, altitude and airspeed."""
    start_armed: bool = True
    """The aircraft starts airborne, so armed by default."""
    cruise_airspeed_m_s: float | None = None
    """AIRSPEED_CRUISE, m/s; None takes the start airspeed."""
    loiter_radius_m: float = 80.0
    """WP_LOITER_RAD, m: the LOITER circle and the GUIDED one until DO_REPOSITION sets one."""
    guided_timeout_s: float = GUIDED_STEERING_TIMEOUT_S
    """Steering silence in GUIDED after which the failsafe is reported, s."""
    adsb: AdsbConfig = field(default_factory=AdsbConfig)
    """ADS-B-in traffic reports."""
    initial_stream_rate_hz: float = DEFAULT_STREAM_RATE_HZ
    """Rate of every telemetry stream before a client asks (0: only HEARTBEAT)."""
    unix_time_at_start_s: float = 1_767_225_600.0
    """Unix time that simulated time 0 stands for (SYSTEM_TIME), s."""
    signing: SigningConfig | None = None
    """MAVLink 2 signing; None accepts unsigned packets."""

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 255:
            raise EndpointConfigError(f"system_id must be 1..255, got {self.system_id}")
        if not 0 < self.v_min_m_s < self.v_max_m_s:
            raise EndpointConfigError(
                f"need 0 < v_min_m_s < v_max_m_s, got {self.v_min_m_s}, {self.v_max_m_s}"
            )
        if self.start_mode not in IMPLEMENTED_MODES:
            raise EndpointConfigError(f"start_mode {self.start_mode!r} is not implemented")
        if not self.guided_timeout_s > 0:
            raise EndpointConfigError(f"guided_timeout_s must be > 0, got {self.guided_timeout_s}")


@dataclass(frozen=True)
class EndpointCounters:
    """What the endpoint received, and what it dropped or refused, since start."""

    datagrams_received: int
    messages_handled: int
    garbage: int
    truncated: int
    bad_packets: int
    unknown_message_ids: int
    bad_signatures: int
    other_system: int
    """Messages addressed to another system id or component."""
    commands_accepted: int
    commands_refused: int
    """COMMAND_ACK with a result other than ACCEPTED."""
    steering_rejected: int
    """SET_* messages with invalid or out-of-range content."""
    steering_ignored: int
    """SET_* messages outside GUIDED or with an unsupported type_mask, ignored as ArduPlane."""
    params_refused: int


@dataclass(frozen=True)
class Received:
    """Outcome of one received datagram."""

    replies: list[bytes]
    """Datagrams to send back, one MAVLink packet each."""
    packets: list[bytes]
    """The datagram's packets whose frame and CRC held (what a .tlog can record; garbage
    and corrupted bytes are only counted)."""
    accepted: int = 0
    """Messages handled: CRC held and, with signing on, the signature too (0: the datagram
    was garbage, or unsigned where signing is on)."""
    verified: int = 0
    """Of those, messages whose signature verified (0 with signing off; RADIO_STATUS,
    accepted unsigned, does not count): who may take an aircraft's telemetry over."""


@dataclass(frozen=True)
class _Lateral:
    """A lateral steering target held until ``expires_s`` (simulated s)."""

    expires_s: float
    bank_rad: float | None = None
    turn_rate_ned_rad_s: float | None = None
    heading_rad: float | None = None
    """Heading (or course, with ``use_course``) to turn to, rad."""
    use_course: bool = False
    turn_rate_limit_rad_s: float = 0.0
    """Largest turn rate while turning to ``heading_rad``, rad/s."""


@dataclass(frozen=True)
class _Destination:
    """Where LOITER or GUIDED (without steering) circles."""

    latitude_rad: float
    longitude_rad: float
    radius_m: float | None = None
    """None: WP_LOITER_RAD."""
    clockwise: bool = True


@dataclass
class _Counts:
    datagrams_received: int = 0
    messages_handled: int = 0
    garbage: int = 0
    truncated: int = 0
    bad_packets: int = 0
    unknown_message_ids: int = 0
    bad_signatures: int = 0
    other_system: int = 0
    commands_accepted: int = 0
    commands_refused: int = 0
    steering_rejected: int = 0
    steering_ignored: int = 0
    params_refused: int = 0


@dataclass(frozen=True)
class _Command:
    """COMMAND_LONG and COMMAND_INT brought to one shape (x, y as floats)."""

    command: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    frame: int | None
    """MAV_FRAME of a COMMAND_INT; None for COMMAND_LONG."""


_DROP_COUNTERS = {
    DropReason.GARBAGE: "garbage",
    DropReason.TRUNCATED: "truncated",
    DropReason.BAD_PACKET: "bad_packets",
    DropReason.BAD_FLAGS: "bad_packets",
    DropReason.BAD_SIGNATURE: "bad_signatures",
    DropReason.UNKNOWN_MESSAGE: "unknown_message_ids",
}


class AutopilotEndpoint:
    """The MAVLink side of one simulated aircraft (sans-I/O). ArduPlane's behaviour; the
    PX4 personality (:mod:`mavlink_bridge.autopilot.px4_personality`) overrides it."""

    ANNOUNCEMENT = "ArduPlane SITL endpoint sysid"
    """First STATUSTEXT, followed by the system id."""

    def __init__(
        self,
        config: EndpointConfig,
        initial_state: VehicleState,
        now_s: float,
        rng: np.random.Generator | None = None,
    ) -> None:
        """Start at simulated time ``now_s`` with the aircraft in ``initial_state``.

        Home is the start position. ``rng`` draws the ADS-B position noise (needed only
        when the noise is on).
        """
        self.config = config
        self._boot_s = now_s
        self._state = initial_state
        self._home = (
            initial_state.latitude_rad,
            initial_state.longitude_rad,
            initial_state.altitude_msl_m,
        )
        cruise = config.cruise_airspeed_m_s
        if cruise is None:
            cruise = initial_state.airspeed_m_s
        cruise = min(max(cruise, math.ceil(config.v_min_m_s)), math.floor(config.v_max_m_s))
        self.params = plane_parameters(
            system_id=config.system_id,
            v_min_m_s=config.v_min_m_s,
            v_max_m_s=config.v_max_m_s,
            cruise_m_s=cruise,
            bank_limit_rad=config.bank_limit_rad,
            adsb_radius_m=config.adsb.radius_m,
            adsb_rate_hz=config.adsb.rate_hz,
            loiter_radius_m=float(round(config.loiter_radius_m)),
        )
        self._encoder = mavlink.MAVLink(None, config.system_id, config.component_id)
        self._decoder = mavlink.MAVLink(None, config.system_id, config.component_id)
        self._verifier: SignatureVerifier | None = None
        if config.signing is not None:
            self._encoder.signing.secret_key = config.signing.key
            self._encoder.signing.link_id = config.signing.link_id
            self._encoder.signing.timestamp = config.signing.initial_timestamp
            self._encoder.signing.sign_outgoing = True
            self._verifier = SignatureVerifier(config.signing)
        self._counts = _Counts()
        self.timesync_answered = -1
        """The largest ts1 of the TIMESYNC answers received to our requests (-1: none)."""
        self._armed = config.start_armed
        self._mode = config.start_mode
        self._airspeed_target_m_s = initial_state.airspeed_m_s
        self._altitude_target_m = initial_state.altitude_msl_m
        self._lateral: _Lateral | None = None
        self._cruise_course_rad = initial_state.course_rad
        self._destination = _Destination(initial_state.latitude_rad, initial_state.longitude_rad)
        self._last_steering_s = now_s
        self._failsafe = False
        self._streams = StreamScheduler(now_s)
        if config.initial_stream_rate_hz > 0:
            for message_id in TELEMETRY_MESSAGE_IDS:
                self._streams.set_rate(message_id, config.initial_stream_rate_hz, now_s)
        self._streams.set_rate(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0 / HEARTBEAT_INTERVAL_S, now_s)
        self._adsb = AdsbTraffic(config.adsb, rng)
        self._pending: list[bytes] = []
        self._deferred: list[Message] | None = None
        self._announced = False
        self._builders = self._message_builders()
        self._command_handlers = self._command_table()
        self._handlers: dict[int, Callable[[Message, float], None]] = {
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_set_attitude_target,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_set_position_target,
            mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            mavlink.MAVLINK_MSG_ID_MISSION_COUNT: self._on_mission_count,
            mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_mission_clear_all,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_mission_request_item,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_mission_request_item,
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: self._on_mission_item_int,
        }

    # ------------------------------------------------------------------ public API

    @property
    def system_id(self) -> int:
        """MAVLink system id."""
        return self.config.system_id

    @property
    def mode(self) -> PlaneMode:
        """Current flight mode."""
        return self._mode

    @property
    def armed(self) -> bool:
        """Whether the aircraft is armed."""
        return self._armed

    @property
    def failsafe_active(self) -> bool:
        """True while GUIDED has had no steering for the timeout and the aircraft loiters."""
        return self._failsafe

    @property
    def guided_destination(self) -> LoiterTarget:
        """The circle LOITER, or GUIDED without steering, flies (centre, altitude, radius)."""
        d = self._destination
        radius = d.radius_m if d.radius_m is not None else self.params["WP_LOITER_RAD"]
        return LoiterTarget(
            d.latitude_rad, d.longitude_rad, self._altitude_target_m, radius, d.clockwise
        )

    @property
    def counters(self) -> EndpointCounters:
        """Snapshot of the receive and refusal counters."""
        c = self._counts
        return EndpointCounters(**c.__dict__)

    def receive_datagram(self, data: bytes, now_s: float) -> list[bytes]:
        """Handle one received datagram at simulated time ``now_s``; returns replies."""
        return self.receive(data, now_s).replies

    def receive(self, data: bytes, now_s: float) -> Received:
        """As :meth:`receive_datagram`, also returning the well-formed packets received."""
        self._counts.datagrams_received += 1
        result = decode_datagram(self._decoder, data, self._verifier)
        for reason in result.drops:
            name = _DROP_COUNTERS[reason]
            setattr(self._counts, name, getattr(self._counts, name) + 1)
        verified = 0
        signing = self._verifier is not None
        for message in result.messages:
            self._handle(message, now_s)
            if signing and message.get_msgId() not in UNSIGNED_ALLOWED_MESSAGE_IDS:
                verified += 1
        return Received(
            replies=self._take_pending(),
            packets=result.packets,
            accepted=len(result.messages),
            verified=verified,
        )

    def tick(self, now_s: float, own: VehicleState, traffic: Traffic | None = None) -> list[bytes]:
        """Advance to ``now_s`` with the aircraft in ``own``; returns telemetry to send.

        ``traffic`` is every aircraft of the simulation (this one is skipped by system id)
        for the ADS-B-in reports; None: no traffic.
        """
        self._state = own
        if not self._announced:
            self._announced = True
            self._text(f"{self.ANNOUNCEMENT} {self.system_id}", mavlink.MAV_SEVERITY_INFO)
        self._update_failsafe(now_s)
        for message_id in self._streams.due(now_s):
            message = self._build_message(message_id, now_s)
            if message is not None:
                self._emit(message)
        if traffic is None:
            return self._take_pending()
        due = self._adsb.due_targets(
            now_s,
            self.system_id,
            own,
            traffic,
            radius_m=self.params["ADSB_LIST_RADIUS"],
            rate_hz=self.params["ADSB_RATE_HZ"],
            max_targets=int(self.params["ADSB_LIST_MAX"]),
        )
        # A noise-free report is the same payload for every receiver: packed once.
        shared = not (self._adsb.noisy or self._encoder.signing.sign_outgoing)
        for index in due:
            if shared and self._deferred is None:
                self._queue(frame_payload(self._encoder, ADSB_VEHICLE_ID, traffic.payload(index)))
            else:
                report = self._adsb.report(traffic.targets[index])
                self._emit(self._encoder.adsb_vehicle_encode(*report))
        return self._take_pending()

    def command(self, now_s: float) -> AutopilotCommand:
        """What the aircraft should hold at ``now_s`` given mode and steering."""
        airspeed = self._airspeed_target_m_s
        altitude = self._altitude_target_m
        if self._mode == PlaneMode.GUIDED:
            lateral = self._lateral
            if lateral is not None and now_s < lateral.expires_s:
                if lateral.heading_rad is not None:
                    return AutopilotCommand(
                        airspeed, altitude, turn_rate_ned_rad_s=self._heading_hold_rate(lateral)
                    )
                return AutopilotCommand(
                    airspeed, altitude, lateral.turn_rate_ned_rad_s, lateral.bank_rad
                )
            # No steering: ArduPlane navigates to its GUIDED destination at once.
            return AutopilotCommand(airspeed, altitude, bank_rad=self._loiter_bank())
        if self._mode == PlaneMode.LOITER:
            return AutopilotCommand(airspeed, altitude, bank_rad=self._loiter_bank())
        return AutopilotCommand(airspeed, altitude, turn_rate_ned_rad_s=self._cruise_rate())

    def raise_stream_rates(self, message_ids: Iterable[int], rate_hz: float, now_s: float) -> None:
        """Stream these messages at ``rate_hz`` at least: a second output (a ground station)
        asking for streams may add or speed them up, never slow the guidance link's."""
        for message_id in message_ids:
            if rate_hz > self._streams.rate_hz(message_id):
                self._streams.set_rate(message_id, rate_hz, now_s)

    def status_text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> list[bytes]:
        """Queue a STATUSTEXT (an event from outside, e.g. the runner) and return it."""
        self._text(text, severity)
        return self._take_pending()

    # ------------------------------------------------------------------ internals

    def _heading_hold_rate(self, lateral: _Lateral) -> float:
        current = self._state.course_rad if lateral.use_course else self._state.yaw_rad
        error_rad = units.wrap_pi((lateral.heading_rad or 0.0) - current)
        limit = lateral.turn_rate_limit_rad_s
        return max(-limit, min(limit, HEADING_HOLD_GAIN_1_S * error_rad))

    def _cruise_rate(self) -> float:
        # CRUISE holds the ground course it was entered on (the start course at boot), so
        # an aircraft that is never steered keeps its heading in wind and turbulence.
        error_rad = units.wrap_pi(self._cruise_course_rad - self._state.course_rad)
        omega = self.config.omega_max_rad_s
        step = CRUISE_TURN_RATE_STEP_RAD_S
        rate = round(CRUISE_COURSE_GAIN_1_S * error_rad / step) * step
        return max(-omega, min(omega, rate))

    def _loiter_bank(self) -> float:
        limit_rad = math.radians(self.params["ROLL_LIMIT_DEG"])
        return loiter_bank_rad(self.guided_destination, self._state, limit_rad)

    def _take_pending(self) -> list[bytes]:
        out, self._pending = self._pending, []
        return out

    def _emit(self, message: Message) -> None:
        if self._deferred is not None:
            self._deferred.append(message)
            return
        self._queue(pack_message(self._encoder, message))

    def _queue(self, packet: bytes) -> None:
        """Send a packet packed with this endpoint's encoder (its seq advances)."""
        self._encoder.seq = (self._encoder.seq + 1) % 256
        if self._verifier is not None:
            # Our signing timestamps never fall behind the newest one we accepted.
            stamp = max(self._encoder.signing.timestamp, self._verifier.timestamp + 1)
            self._encoder.signing.timestamp = stamp
        self._pending.append(packet)

    def _text(self, text: str, severity: int) -> None:
        logger.info("sysid %d: %s", self.system_id, text)
        self._emit(self._encoder.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _time_boot_ms(self, now_s: float) -> int:
        return units.s_to_ms(now_s - self._boot_s)

    def _addressed_elsewhere(self, message: Message) -> bool:
        target_system = getattr(message, "target_system", 0)
        target_component = getattr(message, "target_component", 0)
        if target_system not in (0, self.system_id):
            return True
        return target_component not in (0, self.config.component_id)

    def _handle(self, message: Message, now_s: float) -> None:
        if self._addressed_elsewhere(message):
            self._counts.other_system += 1
            return
        self._counts.messages_handled += 1
        if logger.isEnabledFor(logging.DEBUG):
            logger.debug("sysid %d: got %s", self.system_id, message)
        handler = self._handlers.get(message.get_msgId())
        if handler is not None:
            handler(message, now_s)

    def _update_failsafe(self, now_s: float) -> None:
        lateral_live = self._lateral is not None and now_s < self._lateral.expires_s
        silent_s = now_s - self._last_steering_s
        should = (
            self._mode == PlaneMode.GUIDED
            and not lateral_live
            and silent_s >= self.config.guided_timeout_s
        )
        if should and not self._failsafe:
            self._failsafe = True
            self._text(
                f"GUIDED: no steering for {self.config.guided_timeout_s:.0f}s, loitering at dest",
                mavlink.MAV_SEVERITY_WARNING,
            )
        elif not should and self._failsafe:
            self._failsafe = False
            if self._mode == PlaneMode.GUIDED:
                self._text("GUIDED: steering resumed", mavlink.MAV_SEVERITY_INFO)

    # ---- modes and arming

    def _set_mode(self, mode_number: float, now_s: float) -> int:
        if not float(mode_number).is_integer():
            return mavlink.MAV_RESULT_DENIED
        try:
            mode = PlaneMode(int(mode_number))
        except ValueError:
            return mavlink.MAV_RESULT_FAILED
        if mode not in IMPLEMENTED_MODES:
            return mavlink.MAV_RESULT_FAILED
        # As ArduPlane, every mode change (re-entering GUIDED too) drops forced axes and
        # the speed target, and the altitude target becomes the current altitude.
        self._mode = mode
        self._lateral = None
        self._last_steering_s = now_s
        self._airspeed_target_m_s = self.params["AIRSPEED_CRUISE"]
        self._altitude_target_m = self._state.altitude_msl_m
        self._cruise_course_rad = self._state.course_rad
        # LOITER circles, and GUIDED flies to, the point where the mode was entered.
        self._destination = _Destination(self._state.latitude_rad, self._state.longitude_rad)
        self._update_failsafe(now_s)
        self._text(f"Mode {mode.name}", mavlink.MAV_SEVERITY_INFO)
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, message: Message, now_s: float) -> None:
        if message.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = self._set_mode(float(message.custom_mode), now_s)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, message)

    def _arm_disarm(self, cmd: _Command) -> int:
        arm, force = cmd.params[0], cmd.params[1]
        if arm == 1.0:
            if not self._armed:
                self._armed = True
                self._text("Throttle armed", mavlink.MAV_SEVERITY_INFO)
            return mavlink.MAV_RESULT_ACCEPTED
        if arm == 0.0:
            if not self._armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if force != FORCE_DISARM_MAGIC:
                # ArduPlane refuses to disarm while flying unless forced.
                self._text("Arm: cannot disarm in flight", mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_FAILED
            self._armed = False
            self._text("Throttle disarmed", mavlink.MAV_SEVERITY_INFO)
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_DENIED

    # ---- commands

    def _on_command_long(self, message: Message, now_s: float) -> None:
        cmd = _Command(
            command=message.command,
            params=(message.param1, message.param2, message.param3, message.param4),
            x=message.param5,
            y=message.param6,
            z=message.param7,
            frame=None,
        )
        self._answer_command(cmd, message, now_s)

    def _on_command_int(self, message: Message, now_s: float) -> None:
        cmd = _Command(
            command=message.command,
            params=(message.param1, message.param2, message.param3, message.param4),
            x=float(message.x),
            y=float(message.y),
            z=message.z,
            frame=message.frame,
        )
        self._answer_command(cmd, message, now_s)

    def _answer_command(self, cmd: _Command, request: Message, now_s: float) -> None:
        # The ACK precedes any message the command asked for (MAVLink command protocol),
        # so what the command emits is held back and encoded after the ACK.
        self._deferred = []
        try:
            result = self._run_command(cmd, now_s)
        finally:
            replies, self._deferred = self._deferred, None
        self._ack(cmd.command, result, request)
        for reply in replies:
            self._emit(reply)

    def _ack(self, command: int, result: int, request: Message) -> None:
        logger.debug("sysid %d: command %d -> result %d", self.system_id, command, result)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._counts.commands_accepted += 1
        else:
            self._counts.commands_refused += 1
        ack = self._encoder.command_ack_encode(
            command,
            result,
            0,
            0,
            request.get_srcSystem(),
            request.get_srcComponent(),
        )
        self._emit(ack)

    def _run_command(self, cmd: _Command, now_s: float) -> int:
        handler = self._command_handlers.get(cmd.command)
        if handler is None:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return handler(cmd, now_s)

    def _command_table(self) -> dict[int, Callable[[_Command, float], int]]:
        return {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_do_set_mode,
            MAV_CMD_GUIDED_CHANGE_SPEED: self._cmd_guided_change_speed,
            MAV_CMD_GUIDED_CHANGE_ALTITUDE: self._cmd_guided_change_altitude,
            MAV_CMD_GUIDED_CHANGE_HEADING: self._cmd_guided_change_heading,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._cmd_do_change_speed,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home_position,
            mavlink.MAV_CMD_DO_REPOSITION: self._cmd_do_reposition,
        }

    @staticmethod
    def _finite(*values: float) -> bool:
        return all(math.isfinite(v) for v in values)

    def _cmd_arm_disarm(self, cmd: _Command, now_s: float) -> int:
        if not self._finite(cmd.params[0], cmd.params[1]):
            return mavlink.MAV_RESULT_DENIED
        return self._arm_disarm(cmd)

    def _cmd_do_set_mode(self, cmd: _Command, now_s: float) -> int:
        base_mode, custom_mode = cmd.params[0], cmd.params[1]
        if not self._finite(base_mode, custom_mode):
            return mavlink.MAV_RESULT_DENIED
        if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return self._set_mode(custom_mode, now_s)

    def _airspeed_in_limits(self, speed_m_s: float) -> bool:
        return self.params["AIRSPEED_MIN"] <= speed_m_s <= self.params["AIRSPEED_MAX"]

    def _cmd_guided_change_speed(self, cmd: _Command, now_s: float) -> int:
        speed_type, speed_m_s, accel_m_s2 = cmd.params[0], cmd.params[1], cmd.params[2]
        if not self._finite(speed_type, speed_m_s, accel_m_s2) or accel_m_s2 < 0:
            return mavlink.MAV_RESULT_DENIED
        if self._mode != PlaneMode.GUIDED:
            return mavlink.MAV_RESULT_FAILED
        if speed_type != 0.0:
            return mavlink.MAV_RESULT_DENIED  # only airspeed (0); groundspeed is refused
        if not self._airspeed_in_limits(speed_m_s):
            return mavlink.MAV_RESULT_FAILED  # ArduPlane 4.5+ answers FAILED, not DENIED
        self._airspeed_target_m_s = speed_m_s
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_guided_change_altitude(self, cmd: _Command, now_s: float) -> int:
        altitude = cmd.z
        if not self._finite(altitude):
            return mavlink.MAV_RESULT_DENIED
        if self._mode != PlaneMode.GUIDED:
            return mavlink.MAV_RESULT_FAILED
        if altitude in (0.0, -1.0):
            return mavlink.MAV_RESULT_DENIED
        # COMMAND_LONG carries no frame: ArduPlane takes it as relative to home.
        frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT if cmd.frame is None else cmd.frame
        altitude_msl_m = self._altitude_msl_m(frame, altitude)
        if altitude_msl_m is None:
            return mavlink.MAV_RESULT_DENIED
        self._altitude_target_m = altitude_msl_m
        return mavlink.MAV_RESULT_ACCEPTED

    def _altitude_msl_m(self, frame: int, altitude_m: float) -> float | None:
        """An altitude given in a global frame as MSL, m; None if the frame or value is not
        usable (terrain frames: no terrain model here)."""
        if frame in _RELATIVE_FRAMES:
            altitude_msl_m = self._home[2] + altitude_m
        elif frame in _MSL_FRAMES:
            altitude_msl_m = altitude_m
        else:
            return None
        if not _SANE_ALTITUDE_MSL_M[0] <= altitude_msl_m <= _SANE_ALTITUDE_MSL_M[1]:
            return None
        return altitude_msl_m

    def _global_point(
        self, frame: int, lat_degE7: float, lon_degE7: float, altitude_m: float
    ) -> tuple[float, float, float] | None:
        """(lat rad, lon rad, altitude MSL m) of a global point in degE7; None if it is not
        sane (0, 0 is refused, as ArduPilot's Location::sanitize does)."""
        if not self._finite(lat_degE7, lon_degE7, altitude_m):
            return None
        if (lat_degE7 == 0 and lon_degE7 == 0) or abs(lat_degE7) > 90e7 or abs(lon_degE7) > 180e7:
            return None
        altitude_msl_m = self._altitude_msl_m(frame, altitude_m)
        if altitude_msl_m is None:
            return None
        return (
            units.degE7_to_rad(int(lat_degE7)),
            units.degE7_to_rad(int(lon_degE7)),
            altitude_msl_m,
        )

    def _cmd_do_reposition(self, cmd: _Command, now_s: float) -> int:
        if cmd.frame is None:
            return mavlink.MAV_RESULT_UNSUPPORTED  # ArduPlane: COMMAND_INT only
        _, flags, radius_m, direction = cmd.params
        if not self._finite(flags):
            return mavlink.MAV_RESULT_DENIED
        point = self._global_point(cmd.frame, cmd.x, cmd.y, cmd.z)
        if point is None:
            return mavlink.MAV_RESULT_DENIED
        if self._mode != PlaneMode.GUIDED:
            if not int(flags) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                return mavlink.MAV_RESULT_FAILED
            if self._set_mode(float(PlaneMode.GUIDED), now_s) != mavlink.MAV_RESULT_ACCEPTED:
                return mavlink.MAV_RESULT_FAILED
        # Already in GUIDED, ArduPlane's set_mode returns at once: the forced roll and the
        # speed target stay; only a GUIDED_CHANGE_HEADING hold is cancelled.
        if self._lateral is not None and self._lateral.heading_rad is not None:
            self._lateral = None
        keep_radius = not (math.isfinite(radius_m) and radius_m > 0)
        clockwise = math.isnan(direction) or direction == 0.0
        self._destination = _Destination(
            point[0],
            point[1],
            self._destination.radius_m if keep_radius else float(radius_m),
            clockwise,
        )
        self._altitude_target_m = point[2]
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_guided_change_heading(self, cmd: _Command, now_s: float) -> int:
        heading_type, heading_deg, accel_m_s2 = cmd.params[0], cmd.params[1], cmd.params[2]
        if not self._finite(heading_type, heading_deg, accel_m_s2):
            return mavlink.MAV_RESULT_DENIED
        if self._mode != PlaneMode.GUIDED:
            return mavlink.MAV_RESULT_FAILED
        if heading_type not in (0.0, 1.0) or not 0.0 <= heading_deg < 360.0 or accel_m_s2 < 0:
            return mavlink.MAV_RESULT_DENIED
        airspeed_m_s = max(self._airspeed_target_m_s, 1.0)
        limit = min(self.config.omega_max_rad_s, accel_m_s2 / airspeed_m_s)
        lateral = _Lateral(
            now_s + GUIDED_STEERING_TIMEOUT_S,
            heading_rad=math.radians(heading_deg),
            use_course=heading_type == 0.0,
            turn_rate_limit_rad_s=limit,
        )
        self._steer(lateral, now_s)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_do_change_speed(self, cmd: _Command, now_s: float) -> int:
        speed_type, speed_m_s = cmd.params[0], cmd.params[1]
        if not self._finite(speed_type, speed_m_s):
            return mavlink.MAV_RESULT_DENIED
        if speed_type != 0.0:
            return mavlink.MAV_RESULT_FAILED  # ground speed and climb speed are not modelled
        if not self._airspeed_in_limits(speed_m_s):
            return mavlink.MAV_RESULT_FAILED
        self._airspeed_target_m_s = speed_m_s
        return mavlink.MAV_RESULT_ACCEPTED

    def _message_id_param(self, value: float) -> int | None:
        if not self._finite(value) or not value.is_integer() or not 0 <= value < 2**24:
            return None
        return int(value)

    def _cmd_set_message_interval(self, cmd: _Command, now_s: float) -> int:
        message_id = self._message_id_param(cmd.params[0])
        interval_us = cmd.params[1]
        if message_id is None or not self._finite(interval_us):
            return mavlink.MAV_RESULT_DENIED
        if message_id not in STREAMABLE_MESSAGE_IDS and message_id != 0:
            return mavlink.MAV_RESULT_FAILED
        if interval_us == -1.0:
            self._streams.set_rate(message_id, 0.0, now_s)
        elif interval_us == 0.0:
            self._streams.set_rate(message_id, DEFAULT_MESSAGE_RATE_HZ, now_s)
        elif interval_us > 0:
            self._streams.set_rate(message_id, 1e6 / interval_us, now_s)
        else:
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_get_message_interval(self, cmd: _Command, now_s: float) -> int:
        message_id = self._message_id_param(cmd.params[0])
        if message_id is None:
            return mavlink.MAV_RESULT_DENIED
        rate_hz = self._streams.rate_hz(message_id)
        interval_us = round(1e6 / rate_hz) if rate_hz > 0 else -1
        if message_id not in STREAMABLE_MESSAGE_IDS and message_id != 0:
            interval_us = 0
        self._emit(self._encoder.message_interval_encode(message_id, interval_us))
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, cmd: _Command, now_s: float) -> int:
        message_id = self._message_id_param(cmd.params[0])
        if message_id is None:
            return mavlink.MAV_RESULT_DENIED
        message = self._build_message(message_id, now_s)
        if message is None:
            return mavlink.MAV_RESULT_FAILED
        self._emit(message)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_capabilities(self, cmd: _Command, now_s: float) -> int:
        if cmd.params[0] != 1.0:
            return mavlink.MAV_RESULT_ACCEPTED
        self._emit(self._autopilot_version())
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_get_home_position(self, cmd: _Command, now_s: float) -> int:
        self._emit(self._home_position(now_s))
        return mavlink.MAV_RESULT_ACCEPTED

    # ---- steering messages

    def _steer(self, lateral: _Lateral, now_s: float) -> None:
        self._lateral = lateral
        self._last_steering_s = now_s
        self._update_failsafe(now_s)

    def _on_set_attitude_target(self, message: Message, now_s: float) -> None:
        if self._mode != PlaneMode.GUIDED:
            self._counts.steering_ignored += 1
            return
        mask = message.type_mask
        attitude_used = not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        roll_forced = (
            attitude_used or not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
        )
        if not roll_forced:
            self._counts.steering_ignored += 1
            return
        q = tuple(float(v) for v in message.q)
        if len(q) != 4 or not self._finite(*q):
            self._counts.steering_rejected += 1
            return
        norm = math.sqrt(sum(v * v for v in q))
        if not 0.9 <= norm <= 1.1:
            self._counts.steering_rejected += 1
            return
        w, x, y, z = (v / norm for v in q)
        roll_rad, _, _ = units.quaternion_to_euler_rad((w, x, y, z))
        limit_rad = math.radians(self.params["ROLL_LIMIT_DEG"])
        roll_rad = max(-limit_rad, min(limit_rad, roll_rad))
        # Pitch, yaw (a rudder deflection on Plane) and thrust overrides are not passed on:
        # the vehicle interface carries bank, airspeed and altitude only; TECS keeps them.
        self._steer(_Lateral(now_s + GUIDED_STEERING_TIMEOUT_S, bank_rad=roll_rad), now_s)

    def _on_set_position_target(self, message: Message, now_s: float) -> None:
        if self._mode != PlaneMode.GUIDED:
            self._counts.steering_ignored += 1
            return
        if message.coordinate_frame not in LOCAL_FRAMES:
            self._counts.steering_ignored += 1
            return
        if is_velocity_yaw_rate_mask(message.type_mask):
            vx, vy, vz, yaw_rate = message.vx, message.vy, message.vz, message.yaw_rate
            if not self._finite(vx, vy, vz, yaw_rate) or abs(yaw_rate) > _SANE_YAW_RATE_RAD_S:
                self._counts.steering_rejected += 1
                return
            speed_m_s = math.sqrt(vx * vx + vy * vy + vz * vz)
            if not self._airspeed_in_limits(speed_m_s):
                self._counts.steering_rejected += 1
                return
            omega = self.config.omega_max_rad_s
            turn_rate = max(-omega, min(omega, yaw_rate))
            self._airspeed_target_m_s = speed_m_s
            self._steer(
                _Lateral(now_s + GUIDED_STEERING_TIMEOUT_S, turn_rate_ned_rad_s=turn_rate), now_s
            )
            return
        if not message.type_mask & 4 and message.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED:
            # ArduPlane's own use of this message: the z (down) field moves the altitude target.
            altitude_msl_m = self._home[2] - message.z
            if not self._finite(altitude_msl_m) or not (
                _SANE_ALTITUDE_MSL_M[0] <= altitude_msl_m <= _SANE_ALTITUDE_MSL_M[1]
            ):
                self._counts.steering_rejected += 1
                return
            self._altitude_target_m = altitude_msl_m
            return
        self._counts.steering_ignored += 1

    # ---- streams, time, parameters, mission

    def _on_request_data_stream(self, message: Message, now_s: float) -> None:
        group = DATA_STREAM_GROUPS.get(message.req_stream_id)
        if group is None:
            return
        rate_hz = float(message.req_message_rate) if message.start_stop else 0.0
        for message_id in group:
            self._streams.set_rate(message_id, rate_hz, now_s)

    def _on_timesync(self, message: Message, now_s: float) -> None:
        if message.tc1 == 0:
            self._emit(
                self._encoder.timesync_encode(units.s_to_ns(now_s - self._boot_s), message.ts1)
            )
        else:  # an answer to our own request (the lockstep barrier's)
            self.timesync_answered = max(self.timesync_answered, int(message.ts1))

    def timesync_request(self, token: int) -> list[bytes]:
        """A TIMESYNC request carrying ``token`` in ts1 (a MAVLink component answers it with
        the same ts1, after everything it received before it); returns the packet."""
        self._emit(self._encoder.timesync_encode(0, token))
        return self._take_pending()

    def _param_value(self, name: str) -> Message:
        spec = self.params.spec(name)
        return self._encoder.param_value_encode(
            name.encode("ascii"),
            float(self.params[name]),
            spec.param_type,
            len(self.params),
            self.params.index(name),
        )

    def _on_param_request_list(self, message: Message, now_s: float) -> None:
        for name in self.params.names():
            self._emit(self._param_value(name))

    def _on_param_request_read(self, message: Message, now_s: float) -> None:
        names = self.params.names()
        if 0 <= message.param_index < len(names):
            self._emit(self._param_value(names[message.param_index]))
        elif message.param_id in names:
            self._emit(self._param_value(message.param_id))

    def _on_param_set(self, message: Message, now_s: float) -> None:
        name = message.param_id
        if name not in self.params.names():
            self._counts.params_refused += 1
            return  # ArduPilot ignores unknown names
        try:
            self.params.set(name, float(message.param_value))
        except ParameterError as exc:
            self._counts.params_refused += 1
            self._text(f"Param {exc!s}"[:50], mavlink.MAV_SEVERITY_WARNING)
        # The current value goes back either way, so the client sees what holds.
        self._emit(self._param_value(name))

    def _on_mission_request_list(self, message: Message, now_s: float) -> None:
        self._emit(
            self._encoder.mission_count_encode(
                message.get_srcSystem(), message.get_srcComponent(), 0, message.mission_type
            )
        )

    def _mission_ack(self, message: Message, result: int) -> None:
        self._emit(
            self._encoder.mission_ack_encode(
                message.get_srcSystem(), message.get_srcComponent(), result, message.mission_type
            )
        )

    def _on_mission_count(self, message: Message, now_s: float) -> None:
        result = (
            mavlink.MAV_MISSION_ACCEPTED if message.count == 0 else mavlink.MAV_MISSION_UNSUPPORTED
        )
        self._mission_ack(message, result)

    def _on_mission_clear_all(self, message: Message, now_s: float) -> None:
        self._mission_ack(message, mavlink.MAV_MISSION_ACCEPTED)

    def _on_mission_request_item(self, message: Message, now_s: float) -> None:
        self._mission_ack(message, mavlink.MAV_MISSION_INVALID_SEQUENCE)

    def _on_mission_item_int(self, message: Message, now_s: float) -> None:
        if message.mission_type != mavlink.MAV_MISSION_TYPE_MISSION or message.current not in (
            2,
            3,
        ):
            self._mission_ack(message, mavlink.MAV_MISSION_ERROR)  # no upload in progress
            return
        if message.current == 3:
            altitude_msl_m = self._altitude_msl_m(message.frame, float(message.z))
            if altitude_msl_m is None:
                self._mission_ack(message, mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
                return
            self._altitude_target_m = altitude_msl_m
            self._mission_ack(message, mavlink.MAV_MISSION_ACCEPTED)
            return
        point = self._global_point(message.frame, message.x, message.y, float(message.z))
        if point is None:
            self._mission_ack(message, mavlink.MAV_MISSION_INVALID)
            return
        if self._mode != PlaneMode.GUIDED:
            # ArduPlane's handle_guided_request: only GUIDED takes a guided waypoint.
            self._mission_ack(message, mavlink.MAV_MISSION_ERROR)
            return
        # set_guided_WP: a new destination and direction; the loiter radius stays.
        self._destination = _Destination(point[0], point[1], self._destination.radius_m)
        self._altitude_target_m = point[2]
        self._mission_ack(message, mavlink.MAV_MISSION_ACCEPTED)

    # ---- telemetry messages

    def _build_message(self, message_id: int, now_s: float) -> Message | None:
        builder = self._builders.get(message_id)
        return None if builder is None else builder(now_s)

    def _message_builders(self) -> dict[int, Callable[[float], Message]]:
        return {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda now_s: self._autopilot_version(),
        }

    def _heartbeat(self, now_s: float) -> Message:
        base_mode = (
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
        if self._mode in (PlaneMode.GUIDED, PlaneMode.LOITER):
            base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self._armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self._failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        elif self._armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        return self._encoder.heartbeat_encode(
            mavlink.MAV_TYPE_FIXED_WING,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode,
            int(self._mode),
            status,
            3,
        )

    def _sys_status(self, now_s: float) -> Message:
        sensors = (
            mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS
            | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | mavlink.MAV_SYS_STATUS_AHRS
        )
        return self._encoder.sys_status_encode(
            sensors, sensors, sensors, 100, 12_600, -1, -1, 0, 0, 0, 0, 0, 0
        )

    def _system_time(self, now_s: float) -> Message:
        unix_s = self.config.unix_time_at_start_s + (now_s - self._boot_s)
        return self._encoder.system_time_encode(units.s_to_us(unix_s), self._time_boot_ms(now_s))

    def _gps_raw_int(self, now_s: float) -> Message:
        s = self._state
        return self._encoder.gps_raw_int_encode(
            units.s_to_us(now_s - self._boot_s),
            mavlink.GPS_FIX_TYPE_3D_FIX,
            units.rad_to_degE7(s.latitude_rad),
            units.rad_to_degE7(s.longitude_rad),
            units.m_to_mm(s.altitude_msl_m),
            80,
            120,
            units.m_s_to_cm_s_uint16(s.groundspeed_m_s),
            units.heading_rad_to_cdeg(s.course_rad),
            12,
        )

    def _attitude(self, now_s: float) -> Message:
        s = self._state
        p, q, r = s.body_rates_rad_s
        return self._encoder.attitude_encode(
            self._time_boot_ms(now_s), s.roll_rad, s.pitch_rad, units.wrap_pi(s.yaw_rad), p, q, r
        )

    def _attitude_quaternion(self, now_s: float) -> Message:
        s = self._state
        p, q, r = s.body_rates_rad_s
        quat = units.euler_to_quaternion(s.roll_rad, s.pitch_rad, s.yaw_rad)
        return self._encoder.attitude_quaternion_encode(self._time_boot_ms(now_s), *quat, p, q, r)

    def _global_position_int(self, now_s: float) -> Message:
        s = self._state
        vn, ve, vd = s.velocity_ned_m_s
        return self._encoder.global_position_int_encode(
            self._time_boot_ms(now_s),
            units.rad_to_degE7(s.latitude_rad),
            units.rad_to_degE7(s.longitude_rad),
            units.m_to_mm(s.altitude_msl_m),
            units.m_to_mm(s.altitude_msl_m - self._home[2]),
            units.m_s_to_cm_s_int16(vn),
            units.m_s_to_cm_s_int16(ve),
            units.m_s_to_cm_s_int16(vd),
            units.heading_rad_to_cdeg(s.yaw_rad),
        )

    def _local_position_ned(self, now_s: float) -> Message:
        s = self._state
        north, east, down = frames.geodetic_to_ned_flat_m(
            s.latitude_rad, s.longitude_rad, s.altitude_msl_m, *self._home
        )
        vn, ve, vd = s.velocity_ned_m_s
        return self._encoder.local_position_ned_encode(
            self._time_boot_ms(now_s), north, east, down, vn, ve, vd
        )

    def _vfr_hud(self, now_s: float) -> Message:
        s = self._state
        return self._encoder.vfr_hud_encode(
            s.airspeed_m_s,
            s.groundspeed_m_s,
            units.heading_rad_to_deg_int(s.yaw_rad),
            units.fraction_to_percent(s.throttle),
            s.altitude_msl_m,
            s.climb_rate_m_s,
        )

    def _home_position(self, now_s: float) -> Message:
        lat, lon, alt = self._home
        return self._encoder.home_position_encode(
            units.rad_to_degE7(lat),
            units.rad_to_degE7(lon),
            units.m_to_mm(alt),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            units.s_to_us(now_s - self._boot_s),
        )

    def _extended_sys_state(self, now_s: float) -> Message:
        return self._encoder.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_IN_AIR
        )

    def _autopilot_version(self) -> Message:
        major, minor, patch = ARDUPILOT_VERSION
        version = encode_flight_sw_version(
            FirmwareVersion(major, minor, patch, mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL)
        )
        return self._encoder.autopilot_version_encode(
            _CAPABILITIES,
            version,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            self.system_id,
            [0] * 18,
        )

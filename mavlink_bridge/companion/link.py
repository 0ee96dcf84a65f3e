"""The guidance node's MAVLink side, sans-I/O: datagrams and local time in, datagrams out.

A :class:`GuidanceLink` sits between one :class:`guidance.node.GuidanceNode` and one
autopilot. It is fed the datagrams that arrive from the autopilot (and, with telemetry
neighbours, from the shared network) with the local time of their arrival (the wall
clock live; a .tlog's timestamps in replay), and a periodic :meth:`GuidanceLink.poll`;
each call returns what to send. It never reads a clock and never touches a socket.

Sequence: announce itself with HEARTBEAT (the autopilot's UDP port answers whoever sent
last), wait for the autopilot's HEARTBEAT (:class:`AutopilotNotFoundError` after
``heartbeat_timeout_s``), ask for telemetry (SET_MESSAGE_INTERVAL) and the parameters
that bound the commands (roll limit, airspeed limits; the mission's limits after
``param_timeout_s``), engage the profile's mode and check the ACK, then steer: every own
GLOBAL_POSITION_INT that finds a decision due (at the node's rate of the autopilot clock)
becomes a command at once, so a command follows the telemetry that caused it with no
waiting. If someone else changes the mode while steering, the link stops steering and
does not fight back (the change is logged with both mode names); it resumes only when the
steering mode is selected again.

An autopilot reboot shows as its boot clock going back: the link reports it ("autopilot
rebooted: boot clock went back from 812.3 s to 4.1 s"), re-synchronises at once (the
node forgets what was stamped on the old clock, the telemetry is asked for again) and
stops steering. A rebooted autopilot comes up in another mode, and the link never
re-engages one by itself after a reboot: when a pilot selects the steering mode again,
steering resumes with the next own position (within one decision period). Telemetry that
stops while HEARTBEATs still come is asked for again every ``STREAM_RETRY_S``; an
own-position stream that thins out (under ``STREAM_THIN_FRACTION`` of the rate asked for,
measured on the autopilot's clock over ``STREAM_RATE_WINDOW_S``) is asked for again with
back-off (``STREAM_THIN_BACKOFF_S``), and logged. AUTOPILOT_VERSION is asked for once and
its version logged.

A link that has not steered ``never_steered_warning_s`` after its start logs once why
(:meth:`GuidanceLink.not_steering_reasons`): no HEARTBEAT, no position stream, the mode not
engaged (named), parameters missing, and packets that failed signing by cause (another
key, unsigned while signing, stale) or that were signed while the link has no key.

Delay and loss (docs/robustness.md): only the freshest own position (by time_boot_ms)
triggers a decision, and a tick whose position is lost or late is taken when a fresher
SYSTEM_TIME arrives (on the latest own state, predicted); an ADSB_VEHICLE is dated by
the time-stamped packet nearest to it in the autopilot's sequence numbers; a TIMESYNC
request every ``LATENCY_PROBE_PERIOD_S`` carries the autopilot time of the state decided
on, and its answer gives the command latency on the autopilot's clock alone, which the
node compensates by prediction.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.node import AutopilotClock, Decision, GuidanceNode
from mavlink_bridge.companion.neighbours import (
    NeighbourSource,
    adsb_agent,
    neighbour_from_adsb,
    neighbour_from_global_position,
    own_state_from_global_position,
)
from mavlink_bridge.companion.profiles import (
    ACK_TIMEOUT_S,
    DEFAULT_REPOSITION_LEAD_S,
    DEFAULT_REPOSITION_PERIOD_S,
    DEFAULT_SPEED_THRESHOLD_M_S,
    PX4_AIRSPEED_PARAMS,
    PX4_ROLL_LIMIT_PARAM,
    PX4_SPEED_PARAM,
    ProfileName,
    RepositionSettings,
    SteeringProfile,
    VehicleLimits,
    VehicleView,
    autopilot_problem,
    loiter_radius_m,
    mode_engaged,
    mode_name,
    px4_limits_from_params,
    px4_missing_params,
    set_mode_command,
)
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.codec import pack_message
from mavlink_bridge.wire.framing import DecodeResult, DropReason, decode_datagram, first_message_id
from mavlink_bridge.wire.messages import decode_flight_sw_version
from mavlink_bridge.wire.signing import (
    UNSIGNED_ALLOWED_MESSAGE_IDS,
    SignatureProblem,
    SignatureVerifier,
    SigningConfig,
    is_signed,
    signature_problem,
)

logger = logging.getLogger(__name__)

COMPANION_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
"""Component id of the guidance node (191); it uses its vehicle's system id."""
_TIME_BOOT_MESSAGES = frozenset(
    {"GLOBAL_POSITION_INT", "ATTITUDE", "LOCAL_POSITION_NED", "SYSTEM_TIME"}
)
_ROLL_PARAMS = {"ROLL_LIMIT_DEG": 1.0, "LIM_ROLL_CD": 0.01}
"""Roll-limit parameter names (ArduPlane 4.5+, older) and their factor to degrees."""
_AIRSPEED_MIN_PARAMS = ("AIRSPEED_MIN", "ARSPD_FBW_MIN")
_AIRSPEED_MAX_PARAMS = ("AIRSPEED_MAX", "ARSPD_FBW_MAX")
_ENGAGE_GRACE_S = 2.0
"""After engaging, heartbeats may still show the previous mode for this long, s."""
LATENCY_PROBE_PERIOD_S = 0.5
"""Autopilot time between TIMESYNC requests that measure the command latency, s."""
LATENCY_SAMPLES = 5
"""The latency compensated is the median of this many latest samples."""
MAX_LATENCY_SAMPLE_S = 10.0
"""A latency sample beyond this (or negative) is not one (a reboot in between), s."""
DECISION_GRACE_PERIODS = 0.5
"""A decision of a running grid due this many periods ago with no fresher own position in
is taken when another time-stamped packet arrives (on the latest own state, predicted): a
lost or late position does not skip a tick."""
SEQ_LOOKUP_WINDOW = 32
"""How far in sequence numbers an ADSB_VEHICLE is matched to a time-stamped packet."""
STREAM_RETRY_S = 2.0
"""Local time without own positions (HEARTBEATs coming) after which the telemetry is asked
for again, s: a rebooted autopilot streams only what it is asked for."""
STREAM_RATE_WINDOW_S = 5.0
"""Autopilot time over which the own-position rate is measured, s."""
STREAM_THIN_FRACTION = 0.5
"""An own-position rate below this fraction of the rate asked for is a thinned stream (a
lost SET_MESSAGE_INTERVAL leaves the autopilot's default rate): it is asked for again."""
STREAM_THIN_BACKOFF_S = (5.0, 120.0)
"""First and longest local time between re-requests of a stream that stays thin, s (the
interval doubles each time: the cause may be loss that asking again cannot cure)."""
FINISH_TIMEOUT_S = 6.0
"""Local time a stopping node waits for the autopilot to confirm what it sets back
(px4: FW_AIRSPD_TRIM's start-up value, written PX4_SPEED_PERIOD_S after the last write
and once more a period later without an echo), s."""


class _SeqChain(NamedTuple):
    """A packet of the autopilot whose send time is known without a search."""

    seq: int
    stamp_s: float
    """What :meth:`GuidanceLink._send_time_s` gives for the packet after it, s."""
    arrived_s: float
    """The newest autopilot time when it arrived, s (when this changes, so may the answer)."""
    distance: int
    """How far back in sequence numbers the stamp is (0: this packet is stamped)."""


class GuidanceLinkError(MavlinkBridgeError, RuntimeError):
    """The link cannot do its job."""


class AutopilotNotFoundError(GuidanceLinkError, TimeoutError):
    """No HEARTBEAT from the autopilot within the start-up timeout."""


class WrongAutopilotError(GuidanceLinkError):
    """The HEARTBEAT names an autopilot the profile cannot steer: the node never steers an
    autopilot it has not identified."""


class LinkPhase(Enum):
    """Where the link is in its sequence."""

    WAIT_HEARTBEAT = "wait_heartbeat"
    CONFIGURE = "configure"
    ENGAGE = "engage"
    STEERING = "steering"
    PAUSED = "paused"
    """Someone else changed the mode: not steering, not re-engaging."""


@dataclass(frozen=True)
class LinkConfig:
    """How one node talks to its autopilot."""

    target_system: int
    """The autopilot's system id (agent + 1)."""
    profile: ProfileName = "ardupilot"
    """ardupilot, velocity or px4."""
    neighbours: NeighbourSource = "adsb"
    """Where neighbour positions come from: adsb (own autopilot) or telemetry (shared)."""
    fallback_limits: VehicleLimits | None = None
    """Limits used when the autopilot does not report its parameters (the mission's)."""
    telemetry_rate_hz: float = 20.0
    """Rate asked for GLOBAL_POSITION_INT (and LOCAL_POSITION_NED for px4), Hz."""
    share_rate_hz: float = 5.0
    """With telemetry neighbours: own positions forwarded to the shared network, Hz."""
    heartbeat_timeout_s: float = 10.0
    """Local time to wait for the autopilot's first HEARTBEAT, s."""
    param_timeout_s: float = 5.0
    """Local time to wait for the parameters before using fallback_limits, s."""
    pre_stream_s: float = 1.0
    """px4: setpoints streamed this long (autopilot clock) before OFFBOARD is asked, s."""
    speed_threshold_m_s: float = DEFAULT_SPEED_THRESHOLD_M_S
    """ardupilot: speed change that triggers a new GUIDED_CHANGE_SPEED, m/s."""
    reposition_period_s: float = DEFAULT_REPOSITION_PERIOD_S
    """ardupilot: the GUIDED destination is moved ahead along p this often (autopilot
    clock), s; 0 never moves it (a lapse then flies back to where GUIDED was engaged)."""
    reposition_lead_s: float = DEFAULT_REPOSITION_LEAD_S
    """ardupilot: how far ahead along p, in seconds of flight at the ground speed, s."""
    signing: SigningConfig | None = None
    """MAVLink 2 signing of outgoing packets and checking of incoming ones; None: off."""
    altitude_msl_m: float | None = None
    """ardupilot: this UAV's altitude layer (GUIDED_CHANGE_ALTITUDE when steering starts, and
    DO_REPOSITION's altitude), m above mean sea level; None: hold the engaged altitude."""
    never_steered_warning_s: float = 30.0
    """Local time after start without steering after which one warning says why (no
    HEARTBEAT, no position stream, mode not engaged, parameters missing, signing), s; 0:
    no warning."""

    def __post_init__(self) -> None:
        if not 1 <= self.target_system <= 255:
            raise GuidanceLinkError(f"target_system must be 1..255, got {self.target_system}")
        if not self.telemetry_rate_hz > 0 or not self.share_rate_hz > 0:
            raise GuidanceLinkError("telemetry_rate_hz and share_rate_hz must be positive")
        if not self.never_steered_warning_s >= 0:
            raise GuidanceLinkError(
                f"never_steered_warning_s must be >= 0, got {self.never_steered_warning_s}"
            )
        if not (self.reposition_period_s >= 0 and self.reposition_lead_s >= 0):
            raise GuidanceLinkError(
                "reposition_period_s and reposition_lead_s must be >= 0, got "
                f"{self.reposition_period_s} and {self.reposition_lead_s}"
            )


@dataclass
class LinkOutput:
    """What one call of the link produced."""

    to_autopilot: list[bytes] = field(default_factory=list)
    """Datagrams for the autopilot, one packet each."""
    to_shared: list[bytes] = field(default_factory=list)
    """Datagrams for the shared network (own positions, telemetry neighbours only)."""
    decisions: list[Decision] = field(default_factory=list)
    """Decisions the node took during the call."""
    received_packets: list[bytes] = field(default_factory=list)
    """Well-formed packets that arrived (what a .tlog records)."""

    def extend(self, other: LinkOutput) -> None:
        """Append another output's content."""
        self.to_autopilot += other.to_autopilot
        self.to_shared += other.to_shared
        self.decisions += other.decisions
        self.received_packets += other.received_packets


@dataclass
class LinkCounters:
    """What the link did since start."""

    packets_received: int = 0
    dropped: int = 0
    commands_sent: int = 0
    steering_messages: int = 0
    neighbour_reports: int = 0
    acks_refused: int = 0
    stop_decisions: int = 0
    unsigned_while_signing: int = 0
    """Packets from the autopilot without a signature while this node signs (dropped)."""
    signed_other_key: int = 0
    """Packets from the autopilot signed with another key than this node's (dropped)."""
    signed_stale: int = 0
    """Packets signed with this node's key but replayed or too old (dropped)."""
    signed_without_key: int = 0
    """Signed packets from the autopilot while this node has no key (counted until the
    first steering command): the autopilot then refuses the node's unsigned commands."""


class GuidanceLink:
    """One node's link to its autopilot (sans-I/O)."""

    def __init__(self, config: LinkConfig, node: GuidanceNode, local_s: float) -> None:
        """Start at local time ``local_s``."""
        self.config = config
        self.node = node
        self.clock = AutopilotClock()
        self.phase = LinkPhase.WAIT_HEARTBEAT
        self.counters = LinkCounters()
        sysid = config.target_system
        self._encoder = mavlink.MAVLink(None, sysid, COMPANION_COMPONENT_ID)
        self._parser = mavlink.MAVLink(None, sysid, COMPANION_COMPONENT_ID)
        self._shared_parser = mavlink.MAVLink(None, sysid, COMPANION_COMPONENT_ID)
        self._verifier: SignatureVerifier | None = None
        self._shared_verifier: SignatureVerifier | None = None
        if config.signing is not None:
            self._encoder.signing.secret_key = config.signing.key
            self._encoder.signing.link_id = config.signing.link_id
            self._encoder.signing.timestamp = config.signing.initial_timestamp
            self._encoder.signing.sign_outgoing = True
            self._verifier = SignatureVerifier(config.signing)
            self._shared_verifier = SignatureVerifier(config.signing)
        self._start_local_s = local_s
        self._next_heartbeat_local_s = local_s
        self._params: dict[str, float] = {}
        self._configure_started_local_s: float | None = None
        self._next_request_local_s = local_s
        self._engage_sent_s: float | None = None
        self._engaged_at_s: float | None = None
        self._pre_stream_from_s: float | None = None
        self._custom_mode: int | None = None
        self._airspeed_m_s: float | None = None
        self._local_ned_m: tuple[float, float, float] | None = None
        self._next_share_s = -math.inf
        self._last_own_local_s: float | None = None
        self._next_stream_retry_local_s = -math.inf
        self._version_logged = False
        self._steered = False
        """True once a steering command went out in STEERING."""
        self._never_steered_warned = False
        self._stream_requests = 0
        self._engage_requests = 0
        self._engage_acks = 0
        self._rate_window_start_s: float | None = None
        """Autopilot time at which the own-position rate window began, s."""
        self._positions_in_window = 0
        self._thin_backoff_s = STREAM_THIN_BACKOFF_S[0]
        self._next_thin_retry_local_s = -math.inf
        self._seq_seen: dict[int, tuple[float | None, float]] = {}
        """By sequence number, the recent packets of the autopilot: their own time (s; None
        for a packet without one) and the newest autopilot time when each arrived (s)."""
        self._seq_chain: _SeqChain | None = None
        """The last packet handled, when :meth:`_send_time_s` of it is known without a
        search: a stamped packet, or one after an unbroken run of arrivals from one."""
        self._grid_extrapolated = False
        """A tick was taken on the extrapolated clock past every stamp seen (stale own
        state): the next own state restarts the decision grid."""
        self._next_probe_s = -math.inf
        self._latency_samples: list[float] = []
        self.reboots = 0
        """Autopilot reboots seen (boot clock went back)."""
        self.profile: SteeringProfile | None = None
        self.last_decision: Decision | None = None
        self._finish_from_local_s: float | None = None
        """When :meth:`finish` was first called (local time), s; None: not stopping."""
        self._finish_gave_up = False

    # ---- inputs

    def start(self, local_s: float) -> LinkOutput:
        """The first packets to send (the node's HEARTBEAT)."""
        return self.poll(local_s)

    def receive(self, data: bytes, local_s: float) -> LinkOutput:
        """A datagram from the autopilot arrived at local time ``local_s``."""
        out = LinkOutput()
        result = decode_datagram(self._parser, data, self._verifier)
        if result.drops:
            self.counters.dropped += len(result.drops)
            self._count_signature_failures(result)
        if self._verifier is None and not self._steered:
            self.counters.signed_without_key += sum(map(is_signed, result.packets))
        out.received_packets += result.packets
        for message in result.messages:
            self.counters.packets_received += 1
            self._handle(message, local_s, out)
        if result.messages:
            self._progress(local_s, out)
        return out

    def receive_shared(self, data: bytes, local_s: float) -> LinkOutput:
        """A datagram from the shared network (other vehicles' telemetry)."""
        out = LinkOutput()
        result = decode_datagram(self._shared_parser, data, self._shared_verifier)
        self.counters.dropped += len(result.drops)
        out.received_packets += result.packets
        now_s = self.clock.now(local_s)
        if self.config.neighbours != "telemetry" or now_s is None:
            return out
        for message in result.messages:
            if (
                message.get_type() == "GLOBAL_POSITION_INT"
                and message.get_srcSystem() != self.config.target_system
                and message.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
            ):
                report = neighbour_from_global_position(message, now_s)
                if report is not None:
                    self.node.observe_neighbour(report)
                    self.counters.neighbour_reports += 1
        return out

    def poll(self, local_s: float) -> LinkOutput:
        """Timers: heartbeats, retries, start-up timeouts, staleness. Call at >= 10 Hz."""
        out = LinkOutput()
        if local_s >= self._next_heartbeat_local_s:
            self._send(
                out,
                self._encoder.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                    mavlink.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                ),
            )
            # Often while looking for the autopilot, so a sped-up simulator that starts
            # after the node loses little simulated time; 1 Hz once found.
            searching = self.phase is LinkPhase.WAIT_HEARTBEAT
            self._next_heartbeat_local_s = local_s + (0.1 if searching else 1.0)
        if not self._steered and not self._never_steered_warned:
            self._warn_if_never_steered(local_s)
        if self.phase is LinkPhase.WAIT_HEARTBEAT:
            if local_s - self._start_local_s > self.config.heartbeat_timeout_s:
                signing = self._signing_reasons()
                raise AutopilotNotFoundError(
                    f"no HEARTBEAT from system {self.config.target_system} (component 1) within "
                    f"{self.config.heartbeat_timeout_s:.0f} s: "
                    + (
                        "; ".join(signing)
                        if signing
                        else "is the autopilot running, is the connection string right, and "
                        "does the autopilot send to this address?"
                    )
                )
            return out
        if self.phase is not LinkPhase.CONFIGURE and self._telemetry_missing(local_s):
            logger.info(
                "sysid %d: no own position: asking for telemetry again", self.config.target_system
            )
            self._request_streams(out)
            self._next_stream_retry_local_s = local_s + STREAM_RETRY_S
        elif self.phase is not LinkPhase.CONFIGURE:
            self._check_stream_rate(local_s, out)
        self._progress(local_s, out)
        now_s = self.clock.now(local_s)
        if now_s is None:
            return out
        if (
            self.phase in (LinkPhase.STEERING, LinkPhase.ENGAGE)
            and self.node.due(now_s)
            and (
                self.node.own is None
                or now_s - self.node.own.time_s > self.node.config.own_state_timeout_s
            )
        ):
            # No fresh own state to trigger the tick: the node decides to stop steering.
            self._decide(now_s, out)
            latest_s = self.clock.latest_autopilot_s
            if latest_s is not None and now_s > latest_s + self.node.config.period_s:
                # On the extrapolated clock, past every stamp: if the autopilot's clock
                # stood still meanwhile, the grid is ahead of it (_on_own_position).
                self._grid_extrapolated = True
        return out

    @property
    def steered(self) -> bool:
        """True once a steering command went out with the steering mode engaged."""
        return self._steered

    def not_steering_reasons(self) -> list[str]:
        """Why the link is not steering, as far as it can tell (for the user: each names
        what to check), the signing counts included."""
        if self.phase is LinkPhase.STEERING and self._steered:
            return []
        sysid = self.config.target_system
        steer = self._steering_mode_name()
        reasons: list[str] = []
        if self.phase is LinkPhase.WAIT_HEARTBEAT:
            reasons.append(f"no HEARTBEAT from the autopilot (system {sysid}, component 1)")
        elif self.phase is LinkPhase.CONFIGURE:
            reasons.append(f"parameters missing: {self._missing_params_text()} not reported yet")
        else:
            if self._last_own_local_s is None:
                reasons.append(
                    "no position stream: no GLOBAL_POSITION_INT from the autopilot (asked for "
                    f"{self._stream_requests} times)"
                )
            mode = (
                mode_name(self._custom_mode, self.config.profile)
                if self._custom_mode is not None
                else "unknown"
            )
            if self.phase is LinkPhase.ENGAGE:
                reasons.append(
                    f"mode not engaged: the autopilot is in {mode}, not {steer} (DO_SET_MODE "
                    f"sent {self._engage_requests} times, {self._engage_acks} answered, "
                    f"{self.counters.acks_refused} refused)"
                )
            elif self.phase is LinkPhase.PAUSED:
                reasons.append(
                    f"mode not engaged: the autopilot is in {mode}, changed by someone else or "
                    f"at a reboot (the node never takes it back: select {steer} to resume)"
                )
            elif self._last_own_local_s is not None and not self._steered:
                reasons.append(
                    f"{steer} engaged but no decision steered ({self.counters.stop_decisions} "
                    "stop decisions: own position stale?)"
                )
            if self._limits_from_params() is None:
                reasons.append(
                    f"parameters missing: {self._missing_params_text()} never reported (flying "
                    "on the mission's limits)"
                )
        return reasons + self._signing_reasons()

    def _signing_reasons(self) -> list[str]:
        c = self.counters
        reasons = []
        if c.signed_other_key:
            reasons.append(
                f"{c.signed_other_key} packets signed with another key: check --signing-key "
                "(it must be the autopilot's)"
            )
        if c.unsigned_while_signing:
            reasons.append(
                f"{c.unsigned_while_signing} unsigned packets while signing is on: the "
                "autopilot does not sign (set its key, or run without --signing-key)"
            )
        if c.signed_stale:
            reasons.append(
                f"{c.signed_stale} packets signed with this key but replayed or stale "
                "(signing timestamps)"
            )
        if c.signed_without_key:
            reasons.append(
                f"{c.signed_without_key} signed packets while this node has no signing key: "
                "the autopilot refuses its unsigned commands; pass --signing-key"
            )
        return reasons

    def _missing_params_text(self) -> str:
        missing = [name for name in self._limit_param_names() if name not in self._params]
        return ", ".join(missing) or "roll/airspeed limits"

    def _warn_if_never_steered(self, local_s: float) -> None:
        after_s = self.config.never_steered_warning_s
        if after_s <= 0 or local_s - self._start_local_s < after_s:
            return
        self._never_steered_warned = True
        logger.warning(
            "sysid %d: never steered in %.0f s since start: %s",
            self.config.target_system,
            local_s - self._start_local_s,
            "; ".join(self.not_steering_reasons()),
        )

    def _check_stream_rate(self, local_s: float, out: LinkOutput) -> None:
        """Measure the own-position rate on the autopilot's clock over a window; ask for
        the stream again, with back-off, while it is well under the rate asked for."""
        now_s = self.clock.latest_autopilot_s
        if now_s is None:
            return
        start_s = self._rate_window_start_s
        if start_s is None or now_s < start_s:
            self._rate_window_start_s = now_s
            self._positions_in_window = 0
            return
        span_s = now_s - start_s
        if span_s < STREAM_RATE_WINDOW_S:
            return
        rate_hz = self._positions_in_window / span_s
        self._rate_window_start_s = now_s
        self._positions_in_window = 0
        wanted_hz = self.config.telemetry_rate_hz
        if rate_hz >= STREAM_THIN_FRACTION * wanted_hz:
            self._thin_backoff_s = STREAM_THIN_BACKOFF_S[0]
            return
        if rate_hz == 0 or local_s < self._next_thin_retry_local_s:
            return  # none at all is _telemetry_missing's case
        logger.warning(
            "sysid %d: position stream at %.1f Hz of %.0f Hz requested: asking again (next "
            "time in %.0f s at the earliest if it stays so)",
            self.config.target_system,
            rate_hz,
            wanted_hz,
            self._thin_backoff_s,
        )
        self._request_streams(out)
        self._next_thin_retry_local_s = local_s + self._thin_backoff_s
        self._thin_backoff_s = min(2.0 * self._thin_backoff_s, STREAM_THIN_BACKOFF_S[1])

    def _count_signature_failures(self, result: DecodeResult) -> None:
        """Sort the packets that failed verification by why (off the path of packets that
        verify: only called for a datagram with drops)."""
        failures = result.drops.count(DropReason.BAD_SIGNATURE)
        if not failures or self.config.signing is None:
            return
        key = self.config.signing.key
        unsigned = other_key = 0
        for packet in result.packets:
            problem = signature_problem(key, packet)
            if problem is SignatureProblem.OTHER_KEY:
                other_key += 1
            elif (
                problem is SignatureProblem.UNSIGNED
                and first_message_id(packet) not in UNSIGNED_ALLOWED_MESSAGE_IDS
            ):
                unsigned += 1
        self.counters.signed_other_key += other_key
        self.counters.unsigned_while_signing += unsigned
        self.counters.signed_stale += max(0, failures - other_key - unsigned)

    def finish(self, local_s: float) -> LinkOutput:
        """The node is stopping: no more steering, and what the profile changed on the
        autopilot is set back (px4: FW_AIRSPD_TRIM to its value at start-up). Call until
        :meth:`finished`, feeding :meth:`receive` meanwhile."""
        out = LinkOutput()
        if self._finish_from_local_s is None:
            self._finish_from_local_s = local_s
        profile = self.profile
        now_s = self.clock.now(local_s)
        if profile is not None and now_s is not None and not self.finished(local_s):
            message = profile.restore_speed(self._encoder, now_s)
            if message is not None:
                logger.info(
                    "sysid %d: stopping: setting %s back to %.2f m/s",
                    self.config.target_system,
                    PX4_SPEED_PARAM,
                    profile.trim_at_start_m_s,
                )
                self._send(out, message)
        return out

    def finished(self, local_s: float) -> bool:
        """Whether a stopping node may go: nothing left to set back, or FINISH_TIMEOUT_S
        (local time) passed without the autopilot's confirmation (a warning says so)."""
        profile = self.profile
        if profile is None or not profile.needs_restore or self._finish_gave_up:
            return True
        since = self._finish_from_local_s
        if since is not None and local_s - since > FINISH_TIMEOUT_S:
            self._finish_gave_up = True
            logger.warning(
                "sysid %d: PX4 did not confirm %s back at %.2f m/s within %.0f s: set it by hand",
                self.config.target_system,
                PX4_SPEED_PARAM,
                profile.trim_at_start_m_s,
                FINISH_TIMEOUT_S,
            )
            return True
        return False

    def _progress(self, local_s: float, out: LinkOutput) -> None:
        """Configure and engage as far as what has arrived allows.

        Run after every received datagram as well as from :meth:`poll`, so that each step
        answers the packet that made it possible (the last parameter, the ACK) at once:
        faster against a real autopilot, and a pure function of the packets received, which
        a lockstep simulator relies on."""
        if self._finish_from_local_s is not None:
            return  # stopping: neither configure nor engage
        if self.phase is LinkPhase.CONFIGURE:
            self._configure(local_s, out)
        if self.phase is LinkPhase.ENGAGE:
            now_s = self.clock.now(local_s)
            if now_s is not None:
                self._engage(now_s, out)

    # ---- handling

    def _send(self, out: LinkOutput, message: Message) -> None:
        packet = pack_message(self._encoder, message)
        self._encoder.seq = (self._encoder.seq + 1) % 256
        if self._verifier is not None:
            stamp = max(self._encoder.signing.timestamp, self._verifier.timestamp + 1)
            self._encoder.signing.timestamp = stamp
        out.to_autopilot.append(packet)

    def _handle(self, message: Message, local_s: float, out: LinkOutput) -> None:
        if message.get_srcSystem() != self.config.target_system:
            return
        kind = message.get_type()
        if message.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1:
            return
        seq = message.get_seq()
        chain = self._seq_chain
        self._seq_chain = None
        if kind in _TIME_BOOT_MESSAGES:
            before_s = self.clock.latest_autopilot_s
            boot_s = message.time_boot_ms / 1000.0
            if self.clock.observe(boot_s, local_s) and before_s is not None:
                self._on_reboot(before_s, boot_s, local_s, out)
            arrived = self.clock.latest_autopilot_s or boot_s
            self._seq_seen[seq] = (boot_s, arrived)
            self._seq_chain = _SeqChain(seq, boot_s, arrived, 0)
            if kind != "GLOBAL_POSITION_INT":
                self._tick_without_position(boot_s, out)
        elif (latest := self.clock.latest_autopilot_s) is not None:
            self._seq_seen[seq] = (None, latest)
            if (
                chain is not None
                and chain.seq == (seq - 1) % 256
                and chain.arrived_s == latest
                and chain.distance + 1 < SEQ_LOOKUP_WINDOW
            ):
                self._seq_chain = _SeqChain(seq, chain.stamp_s, latest, chain.distance + 1)
        if kind == "HEARTBEAT":
            self._on_heartbeat(message, local_s, out)
        elif kind == "GLOBAL_POSITION_INT":
            self._last_own_local_s = local_s
            self._positions_in_window += 1
            self._on_own_position(message, out)
        elif kind == "ADSB_VEHICLE" and self.config.neighbours == "adsb":
            # Stamped with the autopilot time of the time-stamped message sent just before
            # it (by sequence number), not extrapolated on the local clock: an autopilot
            # sends its reports of one instant together, and the local time between their
            # arrivals is processing jitter (which would make a lockstep run depend on the
            # machine's load) or, on a delayed link, jitter of the delay, while tslc
            # already rounds the report's age to whole seconds.
            agent = adsb_agent(message)
            if agent is not None and self.clock.latest_autopilot_s is not None:
                self.counters.neighbour_reports += 1
                if self.node.listens_to(agent):  # else dropped before dating and decoding
                    chain = self._seq_chain
                    now_s = chain.stamp_s if chain is not None else self._send_time_s(seq)
                    report = None if now_s is None else neighbour_from_adsb(message, now_s, agent)
                    if report is not None:
                        self.node.observe_neighbour(report)
        elif kind == "VFR_HUD":
            self._airspeed_m_s = float(message.airspeed)
        elif kind == "LOCAL_POSITION_NED":
            self._local_ned_m = (float(message.x), float(message.y), float(message.z))
        elif kind == "PARAM_VALUE":
            self._params[message.param_id] = float(message.param_value)
            if self.profile is not None:
                self.profile.on_param_value(message, self.clock.latest_autopilot_s or 0.0)
        elif kind == "COMMAND_ACK":
            self._on_ack(message, local_s)
        elif kind == "TIMESYNC" and message.tc1 == 0:
            # Every MAVLink component answers a timesync request with its own clock and the
            # request's ts1; a lockstep simulator uses the answer as its barrier.
            self._send(out, self._encoder.timesync_encode(units.s_to_ns(local_s), message.ts1))
        elif kind == "TIMESYNC":
            self._on_latency_sample(message)
        elif kind == "STATUSTEXT":
            logger.info("sysid %d says: %s", self.config.target_system, message.text)
        elif kind == "AUTOPILOT_VERSION" and not self._version_logged:
            self._version_logged = True
            logger.info(
                "sysid %d: autopilot version %s",
                self.config.target_system,
                decode_flight_sw_version(int(message.flight_sw_version)),
            )

    def _send_time_s(self, seq: int) -> float | None:
        """The autopilot time at which the packet numbered ``seq`` was sent: that of the
        time-stamped packet before it in the autopilot's sequence when every packet in
        between has arrived (an autopilot sends its reports of one instant after that
        instant's telemetry), else that of the one after it on the same terms, else the
        nearest before or after; the latest autopilot time when none is known. A late or
        reordered packet so keeps its own time."""
        latest = self.clock.latest_autopilot_s
        if latest is None:
            return None
        candidates: list[tuple[bool, float]] = []
        for direction in (-1, 1):
            complete = True
            for distance in range(1, SEQ_LOOKUP_WINDOW):
                seen = self._seq_seen.get((seq + direction * distance) % 256)
                # A sequence number wraps every few seconds: what a past wrap left is stale.
                if seen is None or abs(latest - seen[1]) > 1.0:
                    complete = False
                    continue
                if seen[0] is not None:
                    candidates.append((complete, seen[0]))
                    break
            if candidates and candidates[0][0]:
                return candidates[0][1]  # complete before it: the one answer, so stop
        for complete, stamp in candidates:
            if complete:
                return stamp
        return candidates[0][1] if candidates else latest

    def _probe_latency(self, state_time_s: float, out: LinkOutput) -> None:
        """A TIMESYNC request whose ts1 is the autopilot time of the state just decided on:
        the autopilot answers with its clock at reception (tc1), after the commands sent
        with it, so tc1 - ts1 is the command latency on the autopilot's clock alone."""
        if state_time_s < self._next_probe_s:
            return
        self._next_probe_s = state_time_s + LATENCY_PROBE_PERIOD_S
        self._send(out, self._encoder.timesync_encode(0, max(1, units.s_to_ns(state_time_s))))

    def _on_latency_sample(self, answer: Message) -> None:
        sample_s = (int(answer.tc1) - int(answer.ts1)) / 1e9
        if not 0.0 <= sample_s <= MAX_LATENCY_SAMPLE_S:
            return
        samples = self._latency_samples
        samples.append(sample_s)
        del samples[:-LATENCY_SAMPLES]
        self.node.set_latency(sorted(samples)[len(samples) // 2])

    def _telemetry_missing(self, local_s: float) -> bool:
        if self.phase not in (LinkPhase.ENGAGE, LinkPhase.STEERING, LinkPhase.PAUSED):
            return False
        last = self._last_own_local_s
        stale = last is None or local_s - last > STREAM_RETRY_S
        return stale and local_s >= self._next_stream_retry_local_s

    def _on_reboot(self, before_s: float, boot_s: float, local_s: float, out: LinkOutput) -> None:
        self.reboots += 1
        steering = self.phase in (LinkPhase.ENGAGE, LinkPhase.STEERING)
        logger.warning(
            "sysid %d: autopilot rebooted: boot clock went back from %.1f s to %.1f s; %s",
            self.config.target_system,
            before_s,
            boot_s,
            "guidance stops steering and will not re-engage (select the steering mode again "
            "to resume)"
            if steering
            else "clock re-synchronised",
        )
        # Everything stamped on the old clock goes: the node's states and decision grid,
        # the engagement time, the sharing and command timers.
        self.node.clock_restarted()
        self._seq_seen.clear()
        self._seq_chain = None
        self._grid_extrapolated = False
        self._next_probe_s = -math.inf
        self._latency_samples.clear()
        self._rate_window_start_s = None
        self._engaged_at_s = None
        self._next_share_s = -math.inf
        self._pre_stream_from_s = None
        if self.profile is not None:
            self.profile.mode_changed()
        if steering:
            self.phase = LinkPhase.PAUSED
        if self.phase is not LinkPhase.CONFIGURE:
            # A rebooted autopilot streams only what it is asked for.
            self._request_streams(out)
            self._next_stream_retry_local_s = local_s + STREAM_RETRY_S

    def _on_heartbeat(self, message: Message, local_s: float, out: LinkOutput) -> None:
        if (
            message.type == mavlink.MAV_TYPE_GCS
            or message.autopilot == mavlink.MAV_AUTOPILOT_INVALID
        ):
            return
        previous_mode = self._custom_mode
        self._custom_mode = int(message.custom_mode)
        engaged = mode_engaged(self._custom_mode, self.config.profile)
        if previous_mode is not None and previous_mode != self._custom_mode:
            logger.info(
                "sysid %d: mode %s -> %s",
                self.config.target_system,
                mode_name(previous_mode, self.config.profile),
                mode_name(self._custom_mode, self.config.profile),
            )
        if self.phase is LinkPhase.WAIT_HEARTBEAT:
            problem = autopilot_problem(self.config.profile, int(message.autopilot))
            if problem is not None:
                raise WrongAutopilotError(f"sysid {self.config.target_system}: {problem}")
            logger.info(
                "sysid %d: autopilot found (custom mode %d)",
                self.config.target_system,
                self._custom_mode,
            )
            self.phase = LinkPhase.CONFIGURE
            self._configure_started_local_s = local_s
            self._next_request_local_s = local_s
            self._request_version(out)
            self._configure(local_s, out)
            return
        now_s = self.clock.now(local_s)
        if self.phase is LinkPhase.ENGAGE and engaged and self.profile is not None:
            self._enter_steering(now_s)
        elif self.phase is LinkPhase.STEERING and not engaged:
            grace = (
                self._engaged_at_s is not None
                and now_s is not None
                and now_s - self._engaged_at_s < _ENGAGE_GRACE_S
            )
            if not grace:
                logger.warning(
                    "sysid %d: mode changed from %s to %s by someone else: guidance stops "
                    "steering and will not re-engage (select the steering mode again to resume)",
                    self.config.target_system,
                    mode_name(previous_mode, self.config.profile)
                    if previous_mode is not None
                    else "?",
                    mode_name(self._custom_mode, self.config.profile),
                )
                self.phase = LinkPhase.PAUSED
        elif self.phase is LinkPhase.PAUSED and engaged:
            logger.warning(
                "sysid %d: steering mode %s selected again: resuming",
                self.config.target_system,
                mode_name(self._custom_mode, self.config.profile),
            )
            self._enter_steering(now_s)

    def _enter_steering(self, now_s: float | None) -> None:
        assert self.profile is not None  # set when configuring ends
        self.phase = LinkPhase.STEERING
        self._engaged_at_s = now_s
        self.profile.mode_changed()
        logger.info("sysid %d: steering (%s profile)", self.config.target_system, self.profile.name)

    def _request_version(self, out: LinkOutput) -> None:
        self._send(
            out,
            self._encoder.command_long_encode(
                self.config.target_system,
                mavlink.MAV_COMP_ID_AUTOPILOT1,
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                0,
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                0,
                0,
                0,
                0,
                0,
                0,
            ),
        )

    def _request_streams(self, out: LinkOutput) -> None:
        self._stream_requests += 1
        rate = self.config.telemetry_rate_hz
        wanted = [(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, rate)]
        wanted.append((mavlink.MAVLINK_MSG_ID_VFR_HUD, rate / 2.0))
        # Stamped on the autopilot's clock: a tick whose own position is lost or late is
        # taken when one of these arrives (_tick_without_position).
        wanted.append((mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, rate))
        if self.config.profile == "px4":
            wanted.append((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, rate))
        for message_id, hz in wanted:
            self._send(
                out,
                self._encoder.command_long_encode(
                    self.config.target_system,
                    mavlink.MAV_COMP_ID_AUTOPILOT1,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    message_id,
                    1e6 / hz,
                    0,
                    0,
                    0,
                    0,
                    0,
                ),
            )

    def _limit_param_names(self) -> list[str]:
        if self.config.profile == "px4":
            return [PX4_ROLL_LIMIT_PARAM, *PX4_AIRSPEED_PARAMS]
        return [*_ROLL_PARAMS, *_AIRSPEED_MIN_PARAMS, *_AIRSPEED_MAX_PARAMS]

    def _limits_from_params(self) -> VehicleLimits | None:
        if self.config.profile == "px4":
            return px4_limits_from_params(self._params)
        roll_deg = next(
            (self._params[n] * f for n, f in _ROLL_PARAMS.items() if n in self._params), None
        )
        v_min = next((self._params[n] for n in _AIRSPEED_MIN_PARAMS if n in self._params), None)
        v_max = next((self._params[n] for n in _AIRSPEED_MAX_PARAMS if n in self._params), None)
        if roll_deg is None or v_min is None or v_max is None:
            return None
        return VehicleLimits(math.radians(roll_deg), v_min, v_max)

    def _reposition_settings(self) -> RepositionSettings | None:
        if self.config.profile != "ardupilot" or self.config.reposition_period_s == 0:
            return None
        dubins = self.node.config.law.limits
        return RepositionSettings(
            self.config.reposition_period_s,
            self.config.reposition_lead_s,
            loiter_radius_m(dubins.v_max_m_s, dubins.omega_max_rad_s),
        )

    def _configure(self, local_s: float, out: LinkOutput) -> None:
        if local_s >= self._next_request_local_s:
            self._request_streams(out)
            self._next_stream_retry_local_s = local_s + STREAM_RETRY_S
            for name in self._limit_param_names():
                self._send(
                    out,
                    self._encoder.param_request_read_encode(
                        self.config.target_system,
                        mavlink.MAV_COMP_ID_AUTOPILOT1,
                        name.encode("ascii"),
                        -1,
                    ),
                )
            self._next_request_local_s = local_s + 1.0
        limits = self._limits_from_params()
        started = self._configure_started_local_s or local_s
        timed_out = local_s - started > self.config.param_timeout_s
        if limits is None and timed_out:
            limits = self.config.fallback_limits
            if limits is None:
                raise GuidanceLinkError(
                    f"sysid {self.config.target_system}: the autopilot did not report its roll "
                    "and airspeed limits and no fallback limits were given"
                )
            if self.config.profile == "px4":
                logger.warning(
                    "sysid %d: PX4 did not report %s within %.0f s; using the mission's limits",
                    self.config.target_system,
                    ", ".join(px4_missing_params(self._params)),
                    self.config.param_timeout_s,
                )
            else:
                logger.warning(
                    "sysid %d: roll/airspeed limits not reported; using the mission's",
                    self.config.target_system,
                )
        elif limits is not None and self.config.profile == "px4":
            logger.info(
                "sysid %d: PX4's %s is %.2f m/s; the px4 profile writes the speed command "
                "there (TECS flies it in OFFBOARD) and sets it back to this when it stops",
                self.config.target_system,
                PX4_SPEED_PARAM,
                self._params[PX4_SPEED_PARAM],
            )
        if limits is None:
            return
        fallback = self.config.fallback_limits
        if fallback is not None:
            # Never command beyond what the mission itself allows.
            limits = VehicleLimits(
                min(limits.roll_limit_rad, fallback.roll_limit_rad),
                max(limits.airspeed_min_m_s, fallback.airspeed_min_m_s),
                min(limits.airspeed_max_m_s, fallback.airspeed_max_m_s),
            )
        logger.info(
            "sysid %d: roll limit %.1f deg, airspeed %.1f..%.1f m/s",
            self.config.target_system,
            math.degrees(limits.roll_limit_rad),
            limits.airspeed_min_m_s,
            limits.airspeed_max_m_s,
        )
        self.profile = SteeringProfile(
            self.config.profile,
            self.config.target_system,
            limits,
            self.config.speed_threshold_m_s,
            self._reposition_settings(),
            self.config.altitude_msl_m,
            self._params.get(PX4_SPEED_PARAM) if self.config.profile == "px4" else None,
        )
        self.phase = LinkPhase.ENGAGE
        if self._custom_mode is not None and mode_engaged(self._custom_mode, self.config.profile):
            # Already in the steering mode (a restarted node): steer at once.
            self._enter_steering(self.clock.now(local_s))

    def _engage(self, now_s: float, out: LinkOutput) -> None:
        if self.config.profile == "px4":
            if (
                self._pre_stream_from_s is None
                or now_s - self._pre_stream_from_s < self.config.pre_stream_s
            ):
                return  # setpoints are streaming from _decide meanwhile
        if self._engage_sent_s is None or now_s - self._engage_sent_s > ACK_TIMEOUT_S:
            self._engage_requests += 1
            self._send(
                out, set_mode_command(self._encoder, self.config.target_system, self.config.profile)
            )
            self._engage_sent_s = now_s

    def _on_ack(self, ack: Message, local_s: float) -> None:
        if ack.command == mavlink.MAV_CMD_DO_SET_MODE and self.phase is LinkPhase.ENGAGE:
            self._engage_acks += 1
            if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                self._enter_steering(self.clock.latest_autopilot_s)
            else:
                self.counters.acks_refused += 1
                entry = mavlink.enums["MAV_RESULT"].get(ack.result)
                logger.warning(
                    "sysid %d: the autopilot refused %s (DO_SET_MODE result %s)%s; retrying",
                    self.config.target_system,
                    self._steering_mode_name(),
                    entry.name if entry is not None else ack.result,
                    " (PX4 takes OFFBOARD only while setpoints stream)"
                    if self.config.profile == "px4"
                    else "",
                )
            return
        if self.profile is not None:
            p = self.profile
            before = _refused(p)
            p.on_ack(ack, self.clock.latest_autopilot_s or 0.0)
            after = _refused(p)
            self.counters.acks_refused += after - before

    def _steering_mode_name(self) -> str:
        if self.config.profile == "px4":
            return "OFFBOARD"
        return "GUIDED"

    def _on_own_position(self, message: Message, out: LinkOutput) -> None:
        state = own_state_from_global_position(message)
        if not self.node.observe_own(state):
            return  # late or reordered: a fresher own state is in already
        if self.config.neighbours == "telemetry" and state.time_s >= self._next_share_s:
            # Forward the autopilot's own packet unchanged (its signature stays valid).
            out.to_shared.append(bytes(message.get_msgbuf()))
            self._next_share_s = state.time_s + 1.0 / self.config.share_rate_hz
        if self._grid_extrapolated:
            # The first own state after ticks on the extrapolated clock: the grid starts
            # again from it (the autopilot's clock may have stood still: a killed and
            # restarted simulator that did not look rebooted, or a paused one).
            self._grid_extrapolated = False
            self.node.restart_grid()
        if self.phase in (LinkPhase.STEERING, LinkPhase.ENGAGE) and self.node.due(state.time_s):
            self._decide(state.time_s, out)
            if self.phase is LinkPhase.STEERING:
                self._probe_latency(state.time_s, out)

    def _tick_without_position(self, now_s: float, out: LinkOutput) -> None:
        """A tick of the running grid whose own position is lost or late (a jittered stream
        brings a fresher one less often than its rate), due ``DECISION_GRACE_PERIODS`` ago
        by another time-stamped packet of the autopilot (stamped ``now_s``): decided on the
        latest own state, predicted to it. Triggered by arrivals, not the local clock, so
        lockstep and in-memory runs stay the same. A grid long overdue (steering resumed, a
        gap) waits for a fresh position instead."""
        own = self.node.own
        if (
            self.phase not in (LinkPhase.STEERING, LinkPhase.ENGAGE)
            or own is None
            or not 0.0 < now_s - own.time_s <= self.node.config.own_state_timeout_s
        ):
            return
        period_s = self.node.config.period_s
        if self.node.due(now_s - DECISION_GRACE_PERIODS * period_s) and not self.node.due(
            now_s - (1.0 + DECISION_GRACE_PERIODS) * period_s
        ):
            self._decide(now_s, out)

    def _decide(self, now_s: float, out: LinkOutput) -> None:
        if self._finish_from_local_s is not None:
            return  # stopping: no more steering
        decision = self.node.tick(now_s)
        if decision is None or self.profile is None:
            return
        self.last_decision = decision
        out.decisions.append(decision)
        if not decision.steering:
            self.counters.stop_decisions += 1
            return
        steer_now = self.phase is LinkPhase.STEERING or (
            self.phase is LinkPhase.ENGAGE and self.config.profile == "px4"
        )
        if not steer_now:
            return
        if self.config.profile == "px4" and self._pre_stream_from_s is None:
            self._pre_stream_from_s = now_s
        view = VehicleView(self._airspeed_m_s, self._local_ned_m)
        messages = self.profile.steer(self._encoder, decision, view, now_s)
        for message in messages:
            self._send(out, message)
            self.counters.steering_messages += 1
        if messages and self.phase is LinkPhase.STEERING:
            self._steered = True


def _refused(profile: SteeringProfile) -> int:
    """The profile's commands refused so far, of every kind."""
    return (
        profile.speed_commands_refused
        + profile.reposition_commands_refused
        + profile.altitude_commands_refused
    )

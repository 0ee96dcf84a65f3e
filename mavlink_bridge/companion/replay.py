"""Replay of a recorded guidance link, sans-I/O: the commands a node would send, compared.

A guidance node's .tlog (``formation guide --tlog``, ``runs/<run>/tlogs/guide-agent<i>.tlog``)
holds, stamped with the node's local clock, every packet the node received (from its
autopilot and, with telemetry neighbours, from the shared network) and every packet it
sent. :func:`replay_link` feeds the received packets, on the log's own clock, to a fresh
:class:`~mavlink_bridge.companion.link.GuidanceLink` (no sockets) and collects what it
sends; :func:`compare_commands` pairs its steering commands with the recorded ones and
measures how far apart they are, field by field.

Poll times are not in the log, but what a poll sent is, stamped with its time and, unlike
the reply to a received packet, not preceded by a received packet of the same stamp: the
link is polled at those times. (A poll that sent nothing changed nothing a later command
shows, except for a stop decision, which only the command CSV records.) Commands are
paired by kind and by the local time of the record that caused them: a command follows
the telemetry that caused it in the same call, so it carries that packet's stamp live and
in replay.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.companion.link import COMPANION_COMPONENT_ID, GuidanceLink
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.ardupilot import MAV_CMD_GUIDED_CHANGE_SPEED
from mavlink_bridge.wire.codec import decode_packet
from mavlink_bridge.wire.framing import first_message_id

logger = logging.getLogger(__name__)

LinkFactory = Callable[[float], GuidanceLink]
"""Builds the link to replay at a local start time (s), exactly as the live node did."""

_POSITION_TARGET_FIELDS = (
    (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE, "x", "north_m"),
    (mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE, "y", "east_m"),
    (mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE, "z", "down_m"),
    (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE, "vx", "velocity_north_m_s"),
    (mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE, "vy", "velocity_east_m_s"),
    (mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE, "vz", "velocity_down_m_s"),
    (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE, "afx", "accel_north_m_s2"),
    (mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE, "afy", "accel_east_m_s2"),
    (mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE, "afz", "accel_down_m_s2"),
    (mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE, "yaw", "yaw_rad"),
    (mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, "yaw_rate", "yaw_rate_rad_s"),
)
"""(ignore bit, MAVLink field, name in the report) of SET_POSITION_TARGET_LOCAL_NED."""


class ReplayError(MavlinkBridgeError, ValueError):
    """A log that cannot be replayed (no packets of the node, no autopilot...)."""


@dataclass(frozen=True)
class SteeringCommand:
    """One steering command, decoded to SI units."""

    kind: str
    """SET_ATTITUDE_TARGET, GUIDED_CHANGE_SPEED or SET_POSITION_TARGET_LOCAL_NED."""
    local_time_s: float
    """Node's local clock when it was sent (the tlog stamp), s."""
    autopilot_time_s: float | None
    """The autopilot's clock then, as the replayed link estimated it, s (None: unknown)."""
    values: tuple[tuple[str, float], ...]
    """(field name with unit, value) pairs: roll_rad, speed_m_s, velocity_north_m_s..."""


def steering_values(message: mavlink.MAVLink_message) -> tuple[str, dict[str, float]] | None:
    """Kind and SI field values of a steering command; None for any other message."""
    kind = message.get_type()
    if kind == "SET_ATTITUDE_TARGET":
        roll_rad, _, _ = units.quaternion_to_euler_rad(tuple(message.q))
        return kind, {"roll_rad": roll_rad}
    if kind == "COMMAND_LONG" and message.command == MAV_CMD_GUIDED_CHANGE_SPEED:
        return "GUIDED_CHANGE_SPEED", {"speed_m_s": float(message.param2)}
    if kind == "SET_POSITION_TARGET_LOCAL_NED":
        mask = int(message.type_mask)
        values = {
            name: float(getattr(message, attribute))
            for bit, attribute, name in _POSITION_TARGET_FIELDS
            if not mask & bit
        }
        return kind, values
    return None


def _source(packet: bytes) -> tuple[int, int]:
    """(system id, component id) from a packet's header."""
    if packet[0] == 0xFD:
        return packet[5], packet[6]
    return packet[3], packet[4]


_REQUEST_IDS = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    }
)
_ANSWER_IDS = frozenset({mavlink.MAVLINK_MSG_ID_COMMAND_ACK, mavlink.MAVLINK_MSG_ID_PARAM_VALUE})


def written_by_autopilot(records: Sequence[tuple[int, bytes]], system_id: int) -> bool:
    """True when a .tlog was written on the autopilot's side of the link (``formation
    sitl``'s sysid<N>.tlog), not by the guidance node.

    Both sides log the same two kinds of packet; what differs is whose answers share the
    stamp of the request: a side logs its own answer in the same call as the request it
    received, while the other side's answer arrives later, in another datagram. So when
    most of the node's commands and parameter requests are followed at once, under the
    same stamp, by the autopilot's COMMAND_ACK or PARAM_VALUE, the autopilot wrote the log
    (measured on tests/data/j3cub-run: 89 of 92 in an endpoint's log, 0 of 92 in the
    node's log of the same link). A hint, not a proof: on one simulated clock (an
    in-memory run) the answer arrives under the request's stamp on both sides, so
    ``formation replay`` acts on it only when the replay does not reproduce the log.
    """
    requests = answered_at_once = 0
    for k, (stamp_us, packet) in enumerate(records):
        if _source(packet) != (system_id, COMPANION_COMPONENT_ID):
            continue
        if first_message_id(packet) not in _REQUEST_IDS:
            continue
        requests += 1
        if k + 1 < len(records):
            next_stamp_us, answer = records[k + 1]
            if (
                next_stamp_us == stamp_us
                and _source(answer) == (system_id, mavlink.MAV_COMP_ID_AUTOPILOT1)
                and first_message_id(answer) in _ANSWER_IDS
            ):
                answered_at_once += 1
    return requests > 0 and 2 * answered_at_once > requests


@dataclass(frozen=True)
class ReplayResult:
    """The recorded and the replayed commands of one link."""

    recorded: tuple[SteeringCommand, ...]
    """Commands in the log, in log order."""
    replayed: tuple[SteeringCommand, ...]
    """Commands the replayed link sent, in order."""
    packets_fed: int
    """Received packets fed to the replayed link."""


def replay_link(
    records: Iterable[tuple[int, bytes]], system_id: int, make_link: LinkFactory
) -> ReplayResult:
    """Feed a guidance link's recorded inbound packets to a fresh link; collect commands.

    ``records``: (timestamp_us, packet) of the node's .tlog, in file order.
    ``system_id``: the vehicle's system id (the node sends as it, component 191); packets
    from it with another component came from its autopilot, packets from other systems
    from the shared network. ``make_link``: builds the link at the first record's time.
    """
    parser = mavlink.MAVLink(None, 255, 0)
    recorded: list[SteeringCommand] = []
    replayed: list[SteeringCommand] = []
    link: GuidanceLink | None = None
    last_poll_s: float | None = None
    fed = 0

    def collect(packets: list[bytes], local_s: float, into: list[SteeringCommand]) -> None:
        assert link is not None  # made before the first packet
        for packet in packets:
            message = decode_packet(parser, packet)
            decoded = steering_values(message)
            if decoded is not None:
                kind, values = decoded
                into.append(
                    SteeringCommand(kind, local_s, link.clock.now(local_s), tuple(values.items()))
                )

    previous_us: int | None = None
    last_sent = True
    for timestamp_us, packet in records:
        local_s = units.us_to_s(timestamp_us)
        sysid, compid = _source(packet)
        sent = sysid == system_id and compid == COMPANION_COMPONENT_ID
        if link is None:
            link = make_link(local_s)
            collect(link.start(local_s).to_autopilot, local_s, replayed)
            last_poll_s = local_s
        elif sent and timestamp_us != previous_us and local_s != last_poll_s:
            # Sent packets that follow no received packet of their stamp came from a poll.
            collect(link.poll(local_s).to_autopilot, local_s, replayed)
            last_poll_s = local_s
        previous_us = timestamp_us
        last_sent = sent
        if sent:
            collect([packet], local_s, recorded)
            continue
        fed += 1
        if sysid == system_id:
            out = link.receive(packet, local_s)
        else:
            out = link.receive_shared(packet, local_s)
        collect(out.to_autopilot, local_s, replayed)
    if link is None or fed == 0:
        raise ReplayError("the log holds no received packets to replay")
    if not last_sent and previous_us is not None:
        # The node logs what a packet caused right after the packet, under its stamp: a
        # log that ends on a received packet may have been cut before those records (a
        # truncated or still-growing log), so of the replay's commands under the last
        # stamp only as many as the log kept are compared.
        end_s = units.us_to_s(previous_us)
        logged_at_end = sum(1 for c in recorded if c.local_time_s == end_s)
        at_end = [c for c in replayed if c.local_time_s == end_s]
        cut = {id(c) for c in at_end[logged_at_end:]}
        replayed = [c for c in replayed if id(c) not in cut]
    if not recorded:
        raise ReplayError(
            f"the log holds no steering command from system {system_id} component "
            f"{COMPANION_COMPONENT_ID}: wrong --agent, or not a guidance node's log?"
        )
    return ReplayResult(tuple(recorded), tuple(replayed), fed)


@dataclass(frozen=True)
class FieldDifference:
    """How one field of one kind of command differs over the paired commands."""

    kind: str
    """The command's kind."""
    field: str
    """The field, with its unit in the name."""
    compared: int
    """Commands paired and compared."""
    identical: int
    """Of those, with exactly the recorded value."""
    max_abs: float
    """Largest |replayed - recorded|, in the field's unit."""
    rms: float
    """Root mean square of replayed - recorded, in the field's unit."""
    worst_autopilot_time_s: float | None
    """Autopilot time of the largest difference, s."""


@dataclass(frozen=True)
class Divergence:
    """The first command (in local time) that differs beyond the tolerance, or is unpaired."""

    kind: str
    local_time_s: float
    """Node's local clock (tlog stamp), s."""
    autopilot_time_s: float | None
    """Autopilot clock, s."""
    description: str
    """What differs, with values and units."""


@dataclass(frozen=True)
class Comparison:
    """Recorded against replayed commands."""

    fields: tuple[FieldDifference, ...]
    """Per kind and field."""
    paired: int
    """Commands paired (same kind, same local time, same order within it)."""
    identical: int
    """Paired commands whose every field equals the recorded one exactly."""
    missing: int
    """Recorded commands the replay did not send."""
    extra: int
    """Commands the replay sent that the log does not hold."""
    beyond_tolerance: int
    """Paired commands with a field differing by more than its tolerance."""
    first_divergence: Divergence | None
    """Earliest command beyond tolerance or unpaired; None when within tolerance."""

    @property
    def within_tolerance(self) -> bool:
        """True when every command is paired and within tolerance."""
        return self.first_divergence is None


def _group(commands: Sequence[SteeringCommand]) -> dict[tuple[str, float], list[SteeringCommand]]:
    groups: dict[tuple[str, float], list[SteeringCommand]] = {}
    for command in commands:
        groups.setdefault((command.kind, command.local_time_s), []).append(command)
    return groups


def compare_commands(result: ReplayResult, tolerances: dict[str, float]) -> Comparison:
    """Pair the replayed commands with the recorded ones and measure the differences.

    ``tolerances``: largest |difference| accepted per field name (roll_rad, speed_m_s...),
    in the field's unit; a field not named must be identical.
    """
    recorded = _group(result.recorded)
    replayed = _group(result.replayed)
    diffs: dict[tuple[str, str], list[tuple[float, float | None]]] = {}
    events: list[Divergence] = []
    paired = identical = missing = extra = beyond = 0
    for key in sorted(set(recorded) | set(replayed)):
        kind, local_s = key
        old, new = recorded.get(key, []), replayed.get(key, [])
        for a, b in zip(old, new, strict=False):
            paired += 1
            va, vb = dict(a.values), dict(b.values)
            same = va == vb
            identical += same
            worst: str | None = None
            for name in sorted(set(va) | set(vb)):
                if name not in va or name not in vb:
                    worst = worst or f"{name} present in only one of them"
                    continue
                d = vb[name] - va[name]
                diffs.setdefault((kind, name), []).append((d, b.autopilot_time_s))
                if abs(d) > tolerances.get(name, 0.0) and worst is None:
                    worst = f"{name} recorded {va[name]:.6g}, replayed {vb[name]:.6g} ({d:+.3g})"
            if worst is not None:
                beyond += 1
                events.append(Divergence(kind, local_s, b.autopilot_time_s, worst))
        for a in old[len(new) :]:
            missing += 1
            events.append(
                Divergence(kind, local_s, a.autopilot_time_s, "recorded, not sent by the replay")
            )
        for b in new[len(old) :]:
            extra += 1
            events.append(
                Divergence(kind, local_s, b.autopilot_time_s, "sent by the replay, not recorded")
            )
    fields = []
    for (kind, name), values in sorted(diffs.items()):
        magnitudes = [abs(d) for d, _ in values]
        k = max(range(len(values)), key=magnitudes.__getitem__)
        fields.append(
            FieldDifference(
                kind,
                name,
                len(values),
                sum(1 for d, _ in values if d == 0.0),
                magnitudes[k],
                math.sqrt(sum(d * d for d, _ in values) / len(values)),
                values[k][1],
            )
        )
    first = min(events, key=lambda e: e.local_time_s) if events else None
    return Comparison(tuple(fields), paired, identical, missing, extra, beyond, first)


def format_comparison(comparison: Comparison, result: ReplayResult) -> str:
    """A readable report: counts, per-field max/RMS difference, first divergence."""
    c = comparison
    lines = [
        f"{result.packets_fed} received packets replayed; {len(result.recorded)} commands "
        f"recorded, {len(result.replayed)} replayed",
        f"{c.paired} paired, {c.identical} identical, {c.beyond_tolerance} beyond tolerance, "
        f"{c.missing} missing, {c.extra} extra",
    ]
    for f in c.fields:
        known = f.worst_autopilot_time_s is not None and f.max_abs > 0.0
        at = f" at t={f.worst_autopilot_time_s:.3f} s" if known else ""
        lines.append(
            f"  {f.kind} {f.field}: {f.identical}/{f.compared} identical, "
            f"max |diff| {f.max_abs:.3g}{at}, RMS {f.rms:.3g}"
        )
    d = c.first_divergence
    if d is None:
        lines.append("all commands within tolerance")
    else:
        at = "unknown" if d.autopilot_time_s is None else f"{d.autopilot_time_s:.3f} s"
        lines.append(
            f"first divergence: {d.kind} at autopilot time {at} "
            f"(log time {d.local_time_s:.6f}): {d.description}"
        )
    return "\n".join(lines)

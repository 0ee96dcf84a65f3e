"""Bad input, signing and logs: nothing raises, nothing bad reaches the aircraft."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bridge_harness import make_harness
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.signing import SigningConfig, load_key, unix_to_signing_timestamp
from mavlink_bridge.wire.tlog import TlogFormatError, TlogWriter, read_tlog

KEY = bytes(range(32))


def _corpus(h: object) -> list[bytes]:
    """Valid packets whose proper effect on the flight is nil (so any change is a bug)."""
    gcs = mavlink.MAVLink(None, 255, 190)
    messages = [
        gcs.heartbeat_encode(6, 8, 0, 0, 4, 3),
        gcs.param_request_list_encode(1, 1),
        gcs.param_request_read_encode(1, 1, b"AIRSPEED_MIN", -1),
        gcs.request_data_stream_encode(1, 1, 0, 10, 1),
        gcs.command_long_encode(1, 1, 511, 0, 30, 100000, 0, 0, 0, 0, 0),
        gcs.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0),
        gcs.timesync_encode(0, 42),
        gcs.mission_request_list_encode(1, 1, 0),
        # steering for another aircraft, and refusals that must stay refusals
        gcs.set_attitude_target_encode(0, 2, 1, 198, [0.9, 0.43, 0, 0], 0, 0, 0, 0),
        gcs.command_long_encode(2, 1, 176, 0, 1, 12, 0, 0, 0, 0, 0),
        gcs.command_int_encode(1, 1, 0, 43000, 0, 0, 0, math.nan, 0, 0, 0, 0, 0),
        gcs.command_int_encode(1, 1, 0, 43000, 0, 0, 0, 99.0, 0, 0, 0, 0, 0),
        gcs.set_attitude_target_encode(0, 1, 1, 198, [math.nan, 0.43, 0, 0], 0, 0, 0, 0),
        gcs.set_attitude_target_encode(0, 1, 1, 198, [5.0, 4.0, 0, 0], 0, 0, 0, 0),
    ]
    out = []
    for m in messages:
        out.append(m.pack(gcs))
        gcs.seq = (gcs.seq + 1) % 256
    out.append(messages[0].pack(gcs, force_mavlink1=True))
    return out


def _fuzz_datagram(rng: np.random.Generator, corpus: list[bytes]) -> bytes:
    kind = rng.integers(6)
    base = corpus[rng.integers(len(corpus))]
    if kind == 0:  # random bytes
        return rng.bytes(int(rng.integers(0, 300)))
    if kind == 1:  # random bytes behind a start marker
        return bytes([0xFD if rng.random() < 0.5 else 0xFE]) + rng.bytes(int(rng.integers(0, 280)))
    if kind == 2:  # truncated
        return base[: int(rng.integers(0, len(base)))]
    if kind == 3:  # flipped bytes
        data = bytearray(base)
        for _ in range(int(rng.integers(1, 4))):
            data[rng.integers(len(data))] ^= int(rng.integers(1, 256))
        return bytes(data)
    if kind == 4:  # unknown message id with a correct-looking frame
        data = bytearray(base)
        if data[0] == 0xFD:
            data[7:10] = int(rng.integers(60000, 2**24)).to_bytes(3, "little")
        return bytes(data)
    # several packets, some mangled, glued into one datagram
    parts = [corpus[rng.integers(len(corpus))] for _ in range(int(rng.integers(2, 5)))]
    glued = bytearray(b"".join(parts))
    glued[rng.integers(len(glued))] ^= 0xFF
    return bytes(glued)


def test_100k_random_and_mutated_datagrams_neither_crash_nor_change_the_flight() -> None:
    rng = np.random.default_rng(20240601)
    fuzzed, reference = make_harness(), make_harness()
    for h in (fuzzed, reference):
        assert h.set_mode(PlaneMode.GUIDED) == mavlink.MAV_RESULT_ACCEPTED
    corpus = _corpus(fuzzed)
    total = 100_000
    per_step = 100
    for step in range(total // per_step):
        bank = math.radians(15.0 * math.sin(0.01 * step))
        for h in (fuzzed, reference):
            h.bank(bank)
        endpoint = fuzzed.endpoints[0]
        for _ in range(per_step):
            endpoint.receive_datagram(_fuzz_datagram(rng, corpus), fuzzed.now_s)
        for h in (fuzzed, reference):
            h.step()
    a, b = fuzzed.fleet.state(), reference.fleet.state()
    for name in ("latitude_rad", "longitude_rad", "altitude_msl_m", "attitude_rad", "airspeed_m_s"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert fuzzed.endpoints[0].mode == PlaneMode.GUIDED
    c = fuzzed.endpoints[0].counters
    assert c.datagrams_received == total + total // per_step + 1
    dropped = c.garbage + c.truncated + c.bad_packets + c.unknown_message_ids
    assert dropped > 0.5 * total
    assert c.other_system > 0 and c.commands_refused > 0 and c.steering_rejected > 0


def _signed_gcs(link_id: int = 1) -> mavlink.MAVLink:
    gcs = mavlink.MAVLink(None, 255, 190)
    gcs.signing.secret_key = KEY
    gcs.signing.link_id = link_id
    gcs.signing.sign_outgoing = True
    gcs.signing.timestamp = unix_to_signing_timestamp(1_767_225_700.0)
    return gcs


def test_signing_rejects_unsigned_and_badly_signed_commands_but_telemetry_flows() -> None:
    signing = SigningConfig(KEY, initial_timestamp=unix_to_signing_timestamp(1_767_225_600.0))
    h = make_harness(signing=signing)
    unsigned = h.gcs.command_long_encode(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0).pack(h.gcs)
    assert h.send_raw(unsigned) == []
    wrong = _signed_gcs()
    wrong.signing.secret_key = bytes(32)
    forged = wrong.command_long_encode(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0).pack(wrong)
    assert h.send_raw(forged) == []
    assert h.endpoints[0].mode == PlaneMode.CRUISE
    assert h.endpoints[0].counters.bad_signatures == 2
    # telemetry keeps flowing, signed
    h.run_for(1.5)
    beats = h.messages("HEARTBEAT")
    assert beats and all(b._header.incompat_flags & 1 for b in beats)
    # a correctly signed command works, and replaying it does not
    good = _signed_gcs()
    packet = good.command_long_encode(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0).pack(good)
    replies = h.send_raw(packet)
    assert [m.result for m in replies if m.get_type() == "COMMAND_ACK"] == [0]
    assert h.endpoints[0].mode == PlaneMode.GUIDED
    assert h.send_raw(packet) == []
    assert h.endpoints[0].counters.bad_signatures == 3


def test_signing_key_file_forms(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(KEY.hex() + "\n")
    phrase = tmp_path / "phrase.key"
    phrase.write_text("correct horse\n")
    import hashlib

    assert load_key(raw) == KEY
    assert load_key(hexfile) == KEY
    assert load_key(phrase) == hashlib.sha256(b"correct horse").digest()
    with pytest.raises(ValueError, match="cannot read"):
        load_key(tmp_path / "missing.key")


def test_tlog_round_trip_and_mavlogdump_reads_it(tmp_path: Path) -> None:
    h = make_harness()
    h.send(h.gcs.request_data_stream_encode(1, 1, 0, 5, 1))
    path = tmp_path / "sysid1.tlog"
    packets: list[bytes] = []
    with TlogWriter(path) as log:
        for step in range(100):
            h.fleet.step(0.02)
            out = h.endpoints[0].tick(h.now_s, h.states()[0])
            for p in out:
                log.write(1_767_225_600_000_000 + step * 20_000, p)
            packets.extend(out)
    records = list(read_tlog(path))
    assert [p for _, p in records] == packets
    assert records[0][0] == 1_767_225_600_000_000
    dump = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "ATTITUDE", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    attitude_lines = [line for line in dump.stdout.splitlines() if "ATTITUDE" in line]
    assert len(attitude_lines) == sum(1 for p in packets if p[7] == 30)
    assert len(attitude_lines) >= 9
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(TlogFormatError):
        list(read_tlog(path))

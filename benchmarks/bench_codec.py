"""Packing and decoding the closed loop's hot messages: pymavlink against wire/codec.py.

For each message, microseconds per packet of ``message.pack(encoder)`` and
``MAVLink.decode`` (the baseline, measured in the same run) and of
:func:`mavlink_bridge.wire.codec.pack_message` and
:func:`~mavlink_bridge.wire.codec.decode_packet` (which give the same bytes and messages;
tests/mavlink_bridge/test_wire_codec.py checks that), best of --repeat rounds.

Usage: PYTHONPATH=. python benchmarks/bench_codec.py [--number 20000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import timeit
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire import codec


def _best_us(call: Callable[[], object], number: int, repeat: int) -> float:
    return min(timeit.repeat(call, number=number, repeat=repeat)) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--number", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    encoder = mavlink.MAVLink(None, 3, 1)
    messages = {
        "GLOBAL_POSITION_INT": encoder.global_position_int_encode(
            1234, 473977000, 85455000, 500000, 100000, 1500, -200, 10, 9000
        ),
        "ATTITUDE": encoder.attitude_encode(1234, 0.1, 0.02, 1.5, 0.01, 0.0, 0.03),
        "VFR_HUD": encoder.vfr_hud_encode(26.5, 27.1, 90, 55, 400.0, 0.2),
        "ADSB_VEHICLE": encoder.adsb_vehicle_encode(
            0xF00002, 473977000, 85455000, 0, 500000, 9000, 2200, 10, b"UAV002", 14, 0, 0x1FF, 0
        ),
        "SET_ATTITUDE_TARGET": encoder.set_attitude_target_encode(
            1234, 1, 1, 198, [0.99, 0.1, 0.0, 0.0], 0, 0, 0, 0.5
        ),
        "TIMESYNC": encoder.timesync_encode(0, 1_234_000_000),
        "HEARTBEAT": encoder.heartbeat_encode(1, 3, 217, 15, 4, 3),
    }
    decoder = mavlink.MAVLink(None)
    n, r = args.number, args.repeat
    print("us per packet, best of", r, "rounds of", n)
    print(
        f"{'message':<20} {'pymavlink pack':>15} {'codec pack':>11} {'pymavlink decode':>17} "
        f"{'codec decode':>13}"
    )
    for name, message in messages.items():
        packet = message.pack(encoder)
        pack_slow = _best_us(lambda m=message: m.pack(encoder), n, r)
        pack_fast = _best_us(lambda m=message: codec.pack_message(encoder, m), n, r)
        decode_slow = _best_us(lambda p=packet: decoder.decode(bytearray(p)), n, r)
        decode_fast = _best_us(lambda p=packet: codec.decode_packet(decoder, p), n, r)
        print(
            f"{name:<20} {pack_slow:>15.2f} {pack_fast:>11.2f} {decode_slow:>17.2f} "
            f"{decode_fast:>13.2f}"
        )


if __name__ == "__main__":
    main()

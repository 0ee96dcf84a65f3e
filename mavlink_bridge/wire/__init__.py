"""What goes over the wire, shared by both ends of a link.

- :mod:`~mavlink_bridge.wire.units`: the one place MAVLink's scaled integers are converted.
- :mod:`~mavlink_bridge.wire.framing`: a datagram (or stream chunk) to packets, never raising.
- :mod:`~mavlink_bridge.wire.signing`: MAVLink 2 signing keys and verification.
- :mod:`~mavlink_bridge.wire.messages`: one decoder per message type, used by the node, the
  logs and the reports alike.
- :mod:`~mavlink_bridge.wire.ardupilot`, :mod:`~mavlink_bridge.wire.modes`: ArduPilot's
  command ids, type masks, frames and Plane modes.
- :mod:`~mavlink_bridge.wire.tlog`: .tlog reading and writing.
- :mod:`~mavlink_bridge.wire.stream_protocol`: the asyncio adapter of a byte stream (TCP,
  serial) that both ends use.

Nothing here imports the flight-dynamics model or the gain-design solver.
"""

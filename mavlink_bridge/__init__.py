"""MAVLink 2 over UDP, TCP and serial: the only place packets are encoded or decoded.

Four rooms, each with its own ``__init__`` that lists what it holds:

- :mod:`~mavlink_bridge.wire`: what both ends share: units, framing, signing, one decoder
  per message, ArduPilot ids and modes, .tlog files.
- :mod:`~mavlink_bridge.autopilot`: the simulated autopilot: one ArduPlane-like endpoint per
  JSBSim aircraft, its transports and the SITL runner (``formation sitl``).
- :mod:`~mavlink_bridge.companion`: the guidance node's link, profiles, neighbour sensing,
  transports and replay (``formation guide``); imports nothing from ``fdm`` and nothing
  that needs cvxpy, so it runs on a companion computer with the ``companion`` extra.
- :mod:`~mavlink_bridge.logs`: flights read back from their tlogs (``formation report``,
  ``formation run``).

Data flows one way: node -> companion link -> wire -> autopilot endpoint -> fleet, and
telemetry comes back through the same wire decoders. Every error raised on purpose derives
from :class:`mavlink_bridge.errors.MavlinkBridgeError`.

Ports and identities: aircraft ``i`` (agent index) is system id ``i + 1``, component 1, on
UDP ``base_port + i``; the default base port is 15500 (clear of 14550, 14540-14549, 14580+,
18570+ and 5760+). Connect with ``udpout:127.0.0.1:15500`` (pymavlink, MAVProxy) or
``udpout://127.0.0.1:15500`` (MAVSDK); the client speaks first.

Only pymavlink's generated dialect classes are used (never ``mavutil``, which sets
process-wide dialect variables on import).
"""

"""The guidance node's side of the link, as it runs on a companion computer.

- :mod:`~mavlink_bridge.companion.link`: the sans-I/O link between one guidance node and
  its autopilot (datagrams and local time in, datagrams out).
- :mod:`~mavlink_bridge.companion.profiles`: how a decision (v, omega) reaches each kind of
  autopilot.
- :mod:`~mavlink_bridge.companion.neighbours`: decoded messages to the node's observations.
- :mod:`~mavlink_bridge.companion.transport`: connection strings and the asyncio
  transports that move the link's bytes.
- :mod:`~mavlink_bridge.companion.replay`: a recorded link fed back to the node offline.

This room imports nothing from ``fdm`` and nothing that needs cvxpy
(tests/mavlink_bridge/test_companion_imports.py proves it).
"""

"""The network between guidance nodes and autopilots in a simulated flight.

- :mod:`~mavlink_bridge.network.faults`: loss, burst loss, delay and jitter, duplication,
  reordering, corruption and cut windows on one direction of one link (netem's meanings),
  seeded, sans-I/O.

Sits above :mod:`mavlink_bridge.autopilot` and :mod:`mavlink_bridge.companion`: it
connects the two, and neither imports it.
"""

"""Reading flights back from their .tlog files.

- :mod:`~mavlink_bridge.logs.flight_log`: every tlog of a run decoded into per-aircraft
  arrays, on the autopilots' clocks (for ``formation report`` and ``formation run``).
- :mod:`~mavlink_bridge.logs.follower`: a tlog read as it grows (progress of a live run).
"""

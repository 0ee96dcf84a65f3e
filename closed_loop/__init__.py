"""The guidance of ``guidance`` flown on the JSBSim aircraft of ``fdm``, without MAVLink.

This package joins the two:

- ``mission_fleet``: a fleet built from a mission, its state in the mission's ENU
  frame, and a mission with its wind overridden;
- ``runner``: ``fly_mission``, the law evaluated at its own rate from the aircraft's
  true states and sent to the autopilots; histories ``(T, n, ...)`` and metrics;
- ``compare``: the same mission on the Dubins unicycle and on JSBSim, with the
  issue's acceptance criteria (``formation compare`` is its command line).
"""

"""The simulated autopilot side: one ArduPlane-like MAVLink endpoint per JSBSim aircraft.

- :mod:`~mavlink_bridge.autopilot.endpoint`: the sans-I/O autopilot (one per aircraft), fed
  datagrams and simulated time, returning datagrams; what it obeys and refuses is
  documented there. :mod:`~mavlink_bridge.autopilot.streams`,
  :mod:`~mavlink_bridge.autopilot.params` and :mod:`~mavlink_bridge.autopilot.adsb` are its
  parts (telemetry scheduling, parameters, ADS-B traffic out).
- :mod:`~mavlink_bridge.autopilot.udp`: the asyncio ``DatagramProtocol`` moving its bytes.
- :mod:`~mavlink_bridge.autopilot.sitl`: the runner serving a whole fleet in one process.
- :mod:`~mavlink_bridge.autopilot.vehicle`: what the endpoint expects of the fleet;
  :mod:`~mavlink_bridge.autopilot.fleet_vehicle` adapts ``fdm``'s JSBSim fleet,
  :mod:`~mavlink_bridge.autopilot.standin_fleet` is a kinematic stand-in for tests.
- :mod:`~mavlink_bridge.autopilot.shared_network`: a relay standing in for a telemetry mesh.
"""

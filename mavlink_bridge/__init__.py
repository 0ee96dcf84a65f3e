"""MAVLink 2 side of the simulation: each aircraft behind its own ArduPlane-like endpoint.

Layers, each in its own module:

- :mod:`~mavlink_bridge.endpoint`: the sans-I/O autopilot (one per aircraft), fed datagrams
  and simulated time, returning datagrams; what it obeys and refuses is documented there.
- :mod:`~mavlink_bridge.udp`: the asyncio ``DatagramProtocol`` moving its bytes.
- :mod:`~mavlink_bridge.sitl`: the runner serving a whole fleet in one process:
  :func:`~mavlink_bridge.sitl.serve_sitl` (blocking, stops on SIGINT/SIGTERM),
  :func:`~mavlink_bridge.sitl.run_sitl` (async, stops on an ``asyncio.Event``) and
  :class:`~mavlink_bridge.sitl.SitlRunner`.
- :mod:`~mavlink_bridge.vehicle`: the interface expected of the fleet
  (:class:`~mavlink_bridge.vehicle.VehicleFleet`); :mod:`~mavlink_bridge.fleet_vehicle`
  adapts ``fdm``'s JSBSim fleet, :mod:`~mavlink_bridge.standin_fleet` is a kinematic
  stand-in for tests and benchmarks.
- :mod:`~mavlink_bridge.units`: the one place MAVLink's scaled integers are converted.
- :mod:`~mavlink_bridge.framing`, :mod:`~mavlink_bridge.signing`,
  :mod:`~mavlink_bridge.tlog`, :mod:`~mavlink_bridge.adsb`, :mod:`~mavlink_bridge.params`,
  :mod:`~mavlink_bridge.streams`, :mod:`~mavlink_bridge.modes`.

``formation sitl MISSION`` (formation_cli/sitl_command.py, docs/sitl.md) serves a
mission's JSBSim fleet through :class:`~mavlink_bridge.fleet_vehicle.FdmFleetVehicle`;
``python -m mavlink_bridge`` serves the stand-in.

Ports and identities: aircraft ``i`` (agent index) is system id ``i + 1``, component 1, on
UDP ``base_port + i``; the default base port is 15500 (clear of 14550, 14540-14549, 14580+,
18570+ and 5760+). Connect with ``udpout:127.0.0.1:15500`` (pymavlink, MAVProxy) or
``udpout://127.0.0.1:15500`` (MAVSDK); the client speaks first.

Only pymavlink's generated dialect classes are used (never ``mavutil``, which sets
process-wide dialect variables on import).
"""

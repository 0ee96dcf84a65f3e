"""Flight dynamics: JSBSim fixed-wing aircraft with a low-level autopilot.

Knows nothing of MAVLink.  SI units and radians at every public boundary;
the world frame is NED (north, east, down) with geodetic latitude and
longitude in radians and altitude above mean sea level in metres.
"""

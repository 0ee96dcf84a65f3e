"""The guidance of ``guidance`` flown on the JSBSim aircraft of ``fdm``, without MAVLink.

This package joins the two: it builds a fleet from a mission and converts
between the fleet's geodetic/NED state and the guidance's local ENU frame.
"""

"""Studies of many flights: ``formation sweep`` and ``formation tune``.

A study flies one mission many times with some of its inputs varied (initial poses,
gain scale, speed, wind, turbulence, link faults) on one of three models, on a local
process pool or a Dask cluster, and writes one table with a row per flight.
"""

"""The mathematics of distributed formation guidance for fixed-wing UAVs.

Fathian, Summers and Gans, "Distributed Formation Control and Navigation of
Fixed-wing UAVs at Constant Altitude": gain design by a semidefinite program
(Algorithm 1), the single-integrator law (2), the fixed-scale law (9), the
unicycle law (20) and its saturated form (21)-(24), and a vectorised
Dubins-unicycle simulator (14)-(15).

This package imports no networking and no flight dynamics.
"""

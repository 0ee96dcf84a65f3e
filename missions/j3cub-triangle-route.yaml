# Triangle of 6 J3Cub aircraft, fixed scale, flying a route: east for 3.3 km, then north.
# Each aircraft moves to the next leg when it passes the line through the corner
# perpendicular to its leg, so the formation breaks at the 90 deg corner (reached at
# t = 98-105 s; the error peaks at 54 % of the size on JSBSim, 60 % on the unicycle) and
# forms again: below 2 % from t = 218 s on JSBSim, 238 s on the unicycle (formation
# compare). Otherwise as j3cub-triangle-fixed-scale.
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-triangle-route
description: "Triangle of 6 J3Cub, fixed scale, law (9) with (21), route east then north"
formation:
  positions_m:
    - [0.000000, 0.000000]
    - [-89.442719, -44.721360]
    - [-89.442719, 44.721360]
    - [-178.885438, -89.442719]
    - [-178.885438, 0.000000]
    - [-178.885438, 89.442719]
graph:
  edges: [[0, 1], [0, 2], [1, 2], [1, 3], [1, 4], [2, 4], [2, 5], [3, 4], [4, 5]]
limits:            # J3Cub's workable envelope (fdm/envelopes/J3Cub.yaml)
  v_min_m_s: 24.0
  v_max_m_s: 38.0
  omega_max_rad_s: 0.15
guidance:
  speed_m_s: 30.0
  waypoints_m:      # ENU east, north, m
    - [-300.0, 0.0]
    - [3000.0, 0.0]
    - [3000.0, 6000.0]
  law: saturated
  gain_scale: 0.08
  turn_gain_rad_per_m: 0.02
  scale_term:       # (9) with f = gain * arctan, d* = each edge's own length
    shaping: arctan
    gain_per_s: 0.002
    distances_m: formation
design:
  norm_bound: 10.0
  form: complex
initial:
  poses:            # [east_m, north_m, heading_deg]; at least 55 m apart
    - [-115.3, 19.5, 74.4]
    - [45.7, 55.3, 37.9]
    - [-214.2, 148.5, 61.1]
    - [-116.9, 218.1, 86.4]
    - [148.1, -10.4, 106.7]
    - [-153.7, 59.3, 134.2]
simulation:
  duration_s: 300.0
  step_s: 0.1
  integrator: rk4
aircraft:
  model: J3Cub
  altitude_msl_m: 400.0
  origin:           # ArduPilot's default SITL site
    latitude_deg: -35.363261
    longitude_deg: 149.165230

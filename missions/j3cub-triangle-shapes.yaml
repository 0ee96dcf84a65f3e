# Triangle of 6 J3Cub aircraft that changes shape in flight, held oriented to p: it
# starts as the triangle of j3cub-triangle-oriented, spreads into a wide chevron for a
# survey swath at t = 100 s on each aircraft's own clock, and closes into a column of
# pairs for a corridor when it takes the second leg of its route (waypoint 1, a 90 deg
# left corner). Each change blends the formation term over transition_s; every stage's
# gains are designed and verified before the flight (docs/oriented.md).
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-triangle-shapes
description: "6 J3Cub, oriented: triangle, chevron at t = 100 s, column of pairs at waypoint 1"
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
  waypoints_m:      # ENU east, north, m: one 90 deg left corner
    - [-300.0, 0.0]
    - [6000.0, 0.0]
    - [6000.0, 6000.0]
  law: saturated
  gain_scale: 0.08
  turn_gain_rad_per_m: 0.02
  scale_term: none
  orientation:      # hold q* rotated to p (Oh, Park, Ahn 2015): positions_m have +x along p
    gain_per_s: 0.05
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
shape_sequence:      # positions_m in the formation frame (+x along p, +y left)
  transition_s: 20.0
  stages:
    - name: chevron
      positions_m:
        - [0.0, 0.0]
        - [-50.0, -110.0]
        - [-50.0, 110.0]
        - [-100.0, -220.0]
        - [-120.0, 0.0]
        - [-100.0, 220.0]
      start:
        time_s: 100.0
    - name: column-of-pairs
      positions_m:
        - [0.0, 35.0]
        - [0.0, -35.0]
        - [-90.0, 35.0]
        - [-180.0, -35.0]
        - [-90.0, -35.0]
        - [-180.0, 35.0]
      start:
        waypoint: 1
simulation:
  duration_s: 400.0
  step_s: 0.1
  integrator: rk4
aircraft:
  model: J3Cub
  altitude_msl_m: 400.0
  origin:           # ArduPilot's default SITL site
    latitude_deg: -35.363261
    longitude_deg: 149.165230

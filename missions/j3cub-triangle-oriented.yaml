# Triangle of 6 J3Cub aircraft held in its orientation to the travel direction: as
# j3cub-triangle (free-scale law (2) with (21)), plus guidance.orientation, the
# displacement term k_o sum_j ((q_j - q_i) - R(p)(q*_j - q*_i)) (docs/oriented.md).
# positions_m are in the formation frame: +x along p (the leader in front), +y to the
# left; flying east (heading_deg 90) they are ENU as written. The orientation term also
# fixes the size (scale 1): without it the same start settles rotated by 148 deg.
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-triangle-oriented
description: "Triangle of 6 J3Cub, oriented to p (orientation term), saturated law (21)"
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
  heading_deg: 90.0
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

# Triangle of 6 J3Cub aircraft held oriented to p along the route of
# j3cub-triangle-oriented-route (corners of 90 and 135 deg, left), turning at each corner
# as one formation: p turns along a fillet (an arc tangent to both legs) at the rate the
# formation can follow rigidly, omega_p = 0.8 min(c - v_min, v_max - c) / r_max
# (6 m/s / 119.3 m: 0.0402 rad/s, radius 746 m), and every aircraft turns p at the same
# place, estimating the formation's centroid from its own position as q_i - R(p) d_i.
# p's rate ramps between 0 and omega_p over 20 s at each end of a fillet (corner_ramp_s).
# The inner aircraft slow and the outer ones speed up by omega_p J R(p) d_i (the law's
# feed-forward). docs/oriented.md has the measurements against the step corners.
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-triangle-oriented-route-fillet
description: "Triangle of 6 J3Cub, oriented to p, 90 and 135 deg corners turned as one (fillet)"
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
  waypoints_m:      # ENU east, north, m: corners of 90 deg (left) and 135 deg (left)
    - [-300.0, 0.0]
    - [3000.0, 0.0]
    - [3000.0, 4500.0]
    - [-181.98, 1318.02]
  law: saturated
  gain_scale: 0.08
  turn_gain_rad_per_m: 0.02
  scale_term: none
  orientation:      # hold q* rotated to p (Oh, Park, Ahn 2015): positions_m have +x along p
    gain_per_s: 0.05
  corner: fillet    # p turns along an arc at the rigid-turn rate (default: 0.8 of the bound)
                    # corner_turn_rate_rad_s and corner_ramp_s (20 s) are optional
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
  duration_s: 500.0
  step_s: 0.1
  integrator: rk4
aircraft:
  model: J3Cub
  altitude_msl_m: 400.0
  origin:           # ArduPilot's default SITL site
    latitude_deg: -35.363261
    longitude_deg: 149.165230

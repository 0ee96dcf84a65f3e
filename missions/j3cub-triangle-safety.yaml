# j3cub-triangle with the horizontal safety filter (docs/safety.md) and a start where two
# aircraft collide without it. The turning-circle barrier keeps D on the unicycle from any
# start where every pair's barrier is non-negative (this one is, for the lead states too); on
# JSBSim it does not keep D in every flight, so D is twice the 30 m wanted (30 m was kept in
# 11 of 12 random starts).
# Otherwise as j3cub-triangle: 6 J3Cub, edges 100 m and 89.4 m, free scale, law (21).
name: j3cub-triangle-safety
description: "Triangle of 6 J3Cub, free scale, saturated law (21), flight-dynamics envelope"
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
design:
  norm_bound: 10.0
  form: complex
initial:
  poses:            # [east_m, north_m, heading_deg]; without the filter agents 1 and 2
                    # come within 1.1 m at 48.6 s, with it no two within 63 m
    - [-230.1, -78.3, 154.1]
    - [-49.3, -151.8, 164.5]
    - [253.6, -224.7, 91.6]
    - [217.4, -20.1, 109.6]
    - [108.0, 52.8, 187.6]
    - [-10.2, 260.9, 196.4]
safety:             # docs/safety.md: on JSBSim, twice the separation wanted (30 m) as D
  distance_m: 60.0
  gamma_per_s: 2.0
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

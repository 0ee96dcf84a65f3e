# Triangle of 6 J3Cub aircraft, fixed scale: j3cub-triangle with the scale term of (9)
# holding every edge at its own length (100 m and 89.4 m).
# The scale gain: f(x) = gain arctan(x) with x in m pulls an edge of length d with up to
# gain * pi/2 * d m/s; 0.002 1/s gives 0.3 m/s on a 100 m edge, small against the
# saturation u_max = 7 m/s. On JSBSim 0.005 1/s no longer converged below 1 %, 0.002 did
# (unicycle 40 s, JSBSim 65 s; 0.001: 49 s and 81 s).
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-triangle-fixed-scale
description: "Triangle of 6 J3Cub, fixed scale, law (9) saturated by (21), flight-dynamics envelope"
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

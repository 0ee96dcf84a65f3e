# Square grid of 9 J3Cub aircraft, fixed scale: j3cub-grid with the scale term of (9)
# holding every edge at 100 m. Scale gain 0.003 1/s (unicycle 71 s, JSBSim 102 s;
# 0.002: 79 s and 131 s; 0.001: 101 s and 222 s). On JSBSim the free-scale grid would
# settle at scale 1.3, so the scale term has more to pull back than on the unicycle.
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-grid-fixed-scale
description: "Square grid of 9 J3Cub, fixed scale, law (9) saturated by (21), flight-dynamics envelope"
formation:
  positions_m:
    - [0.0, 0.0]
    - [0.0, -100.0]
    - [0.0, -200.0]
    - [-100.0, 0.0]
    - [-100.0, -100.0]
    - [-100.0, -200.0]
    - [-200.0, 0.0]
    - [-200.0, -100.0]
    - [-200.0, -200.0]
graph:
  edges: [[0, 1], [0, 3], [1, 2], [1, 4], [2, 5], [3, 4], [3, 6], [4, 5], [4, 7], [5, 8], [6, 7], [7, 8]]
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
    gain_per_s: 0.003
    distances_m: formation
design:
  norm_bound: 10.0
  form: complex
initial:
  poses:            # [east_m, north_m, heading_deg]
    - [273.2, 240.2, 93.9]
    - [223.8, 243.9, 65.9]
    - [115.0, 185.2, 111.8]
    - [172.6, 159.0, 83.5]
    - [82.5, 74.6, 203.8]
    - [135.5, 68.3, 167.9]
    - [241.3, 295.8, 257.7]
    - [9.0, 160.7, 131.3]
    - [26.1, 240.6, 126.4]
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

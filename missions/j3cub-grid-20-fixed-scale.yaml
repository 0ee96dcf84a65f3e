# Jittered grid of 20 J3Cub aircraft, fixed scale: j3cub-grid-20 with the scale term of (9)
# holding every edge at its own length (the closest two 75.2 m apart), scale gain 0.003 1/s
# as j3cub-grid-fixed-scale's. The safety study's 20-agent formation at a known size: a
# free-scale formation settles at a size its start sets, which may leave no room for the
# safety distance (docs/safety.md). Frame: ENU metres; headings compass deg.
name: j3cub-grid-20-fixed-scale
description: "Jittered grid of 20 J3Cub, fixed scale, law (9) saturated by (21), flight-dynamics envelope"
formation:
  positions_m:
    - [0.342, 13.597]
    - [112.247, -5.103]
    - [197.02, -5.274]
    - [305.697, -0.561]
    - [407.469, -18.473]
    - [15.665, -100.964]
    - [106.804, -101.366]
    - [196.209, -95.369]
    - [308.245, -102.025]
    - [398.472, -93.143]
    - [-8.703, -215.144]
    - [103.95, -206.706]
    - [180.797, -208.141]
    - [295.324, -211.932]
    - [385.075, -199.634]
    - [8.972, -302.331]
    - [92.564, -296.15]
    - [207.172, -303.0]
    - [305.447, -289.571]
    - [397.93, -308.135]
graph:
  edges: [[0, 1], [0, 5], [0, 6], [1, 2], [1, 6], [1, 7], [2, 3], [2, 7], [2, 8], [3, 4], [3, 8], [3, 9], [4, 9], [5, 6], [5, 10], [5, 11], [6, 7], [6, 11], [6, 12], [7, 8], [7, 12], [7, 13], [8, 9], [8, 13], [8, 14], [9, 14], [10, 11], [10, 15], [10, 16], [11, 12], [11, 16], [11, 17], [12, 13], [12, 17], [12, 18], [13, 14], [13, 18], [13, 19], [14, 19], [15, 16], [16, 17], [17, 18], [18, 19]]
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
  poses:            # [east_m, north_m, heading_deg]: grid-jittered-20's, scaled
    - [-34.8, -412.3, 140.461]
    - [552.7, -128.1, 312.042]
    - [551.8, -121.9, 243.466]
    - [305.5, -36.0, 345.35]
    - [425.5, 191.2, 4.905]
    - [590.2, -100.5, 66.515]
    - [93.3, -512.2, 126.239]
    - [607.0, -447.6, 309.192]
    - [592.2, 27.2, 166.921]
    - [117.8, -486.5, 91.675]
    - [597.2, -447.4, 197.141]
    - [473.6, -306.0, 222.725]
    - [556.9, 34.6, 111.219]
    - [-167.8, 199.5, 325.605]
    - [-191.4, -21.3, 314.445]
    - [538.0, -447.6, 36.417]
    - [41.2, -25.0, 10.928]
    - [391.3, -166.0, 40.289]
    - [202.9, -284.9, 89.309]
    - [107.5, 150.1, 273.595]
simulation:
  duration_s: 400.0
  step_s: 0.1
  integrator: rk4
aircraft:
  model: J3Cub
  altitude_msl_m: 400.0
  origin:
    latitude_deg: -35.363261
    longitude_deg: 149.165230

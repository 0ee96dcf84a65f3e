# j3cub-triangle-turbulence with altitude layers: agent i flies at 400 + 10 i m MSL.
# j3cub-triangle in a steady 5 m/s wind (towards south-east) with JSBSim's milspec (Dryden)
# turbulence, moderate: severity 3, 7.7 m/s at 20 ft, as fdm's tracking benchmark.
# Every aircraft has its own turbulence seed, so the gusts are independent between
# aircraft 100 m apart (real turbulence is correlated over hundreds of metres): a harsh case.
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-triangle-turbulence-layers
description: "Triangle of 6 J3Cub, free scale, law (21), 5 m/s wind and moderate turbulence"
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
  altitude_layers_m:  # agent i at 400 + 10 i m MSL (issue 12: vertical separation)
    spacing_m: 10.0
  origin:           # ArduPilot's default SITL site
    latitude_deg: -35.363261
    longitude_deg: 149.165230
wind:               # the velocity of the air (where it blows to), m/s
  north_m_s: -4.0
  east_m_s: 3.0
  down_m_s: 0.0
  turbulence:
    severity: 3
    windspeed_20ft_m_s: 7.7

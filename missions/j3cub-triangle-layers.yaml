# j3cub-triangle with altitude layers: agent i flies at 400 + 10 i m MSL (aircraft.altitude_layers_m).
# Triangle of 6 J3Cub aircraft: the paper's triangle scaled by 10 (edges 100 m and 89.4 m),
# sized for turn radii of about 200 m (c = 30 m/s at omega_max = 0.15 rad/s). Free scale:
# from these starts the formation settles at scale 0.92 (edges about 88 m) on JSBSim.
# Gains tuned on the unicycle and on JSBSim (formation compare): gain_scale 0.08 puts the
# slowest formation mode at about 0.11 1/s, turn_gain 0.02 rad/m gives a heading loop of
# k c = 0.6 1/s, slower than the autopilot's turn-rate loop (settles in about 1.5 s).
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-triangle-layers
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

# Square grid of 9 J3Cub aircraft: the paper's grid scaled by 10 (edges 100 m), sized for
# turn radii of about 200 m (c = 30 m/s at omega_max = 0.15 rad/s). Free scale.
# Starts: the paper's grid starts scaled by 10, headings as the paper's (three aircraft
# start flying west or south and must turn round). Free scale: from these starts the grid
# settles at scale 0.95 (edges 95 m) on the unicycle and 1.31 (131 m) on JSBSim, whose
# lagging airspeed and turn rate stretch the turn-rounds (formation compare).
# Gains as j3cub-triangle's: gain_scale 0.16 converged on the unicycle in 60 s but on JSBSim
# only in 105 s with a slow residual oscillation; 0.25 did not converge on JSBSim.
# Frame: ENU metres from the aircraft origin; headings in compass degrees; agents from 0.
name: j3cub-grid
description: "Square grid of 9 J3Cub, free scale, saturated law (21), flight-dynamics envelope"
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
  scale_term: none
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

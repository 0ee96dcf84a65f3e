# Triangle of 3 PX4 SIH airplanes (airframe 10041) for `formation guide --profile px4`
# against a real PX4 SITL (shared/reference/autopilot-sitl/px4-sitl-runbook.md): edges
# 100 m, 100 m and 89.4 m (the j3cub triangle's first three agents), free scale.
# Speeds: FW_AIRSPD_MIN..FW_AIRSPD_MAX is 10..20 m/s, but the SIH airplane (SIH_T_MAX 6 N)
# flies no faster than about 14 m/s at full throttle (TECS asked 15 and got 13.5-13.9 at a
# throttle of 0.95-0.98 on the first flight), so v is 11..14 m/s around c = 12.5 m/s.
# omega_max 0.2 rad/s is a 70 m radius at v_max, a bank of about 14 degrees at c (FW_R_LIM
# is 50). turn_gain 0.02 rad/m: a heading loop of k c = 0.25 1/s.
# No aircraft section: PX4's SIH is the dynamics (the mission is not flown on JSBSim).
# Frame: ENU metres from agent 0's home; headings in compass degrees; agents from 0.
name: px4-sih-triangle
description: "Triangle of 3 PX4 SIH airplanes, free scale, saturated law (21)"
formation:
  positions_m:
    - [0.000000, 0.000000]
    - [-89.442719, -44.721360]
    - [-89.442719, 44.721360]
graph:
  edges: [[0, 1], [0, 2], [1, 2]]
limits:            # inside what the SIH airplane flies (see above)
  v_min_m_s: 11.0
  v_max_m_s: 14.0
  omega_max_rad_s: 0.2
guidance:
  speed_m_s: 12.5
  heading_deg: 90.0
  law: saturated
  gain_scale: 0.08
  turn_gain_rad_per_m: 0.02
  scale_term: none
design:
  norm_bound: 10.0
  form: complex
initial:
  poses:            # [east_m, north_m, heading_deg]: the three PX4 homes (200 m apart)
    - [0.0, 0.0, 90.0]
    - [-200.0, 0.0, 90.0]
    - [200.0, 0.0, 90.0]
simulation:
  duration_s: 300.0
  step_s: 0.1
  integrator: rk4

# Square grid of 9 UAVs, fixed scale, law (9) saturated by (21)
# Setup from the authors' published code (shared/reference/paper-setup.md).
# Frame: ENU (east, north) in metres; headings are compass degrees (from north, clockwise).
# The paper's x axis is east, so its p = [1, 0] is heading 90 and its theta is 90 - heading.
# Agents are numbered from 0 (the paper numbers them from 1).
name: grid-fixed-scale
description: "Square grid of 9 UAVs, fixed scale, law (9) saturated by (21) (paper Fig. 7)"
formation:
  positions_m:
    - [0.0000000000, 0.0000000000]
    - [0.0000000000, -10.0000000000]
    - [0.0000000000, -20.0000000000]
    - [-10.0000000000, 0.0000000000]
    - [-10.0000000000, -10.0000000000]
    - [-10.0000000000, -20.0000000000]
    - [-20.0000000000, 0.0000000000]
    - [-20.0000000000, -10.0000000000]
    - [-20.0000000000, -20.0000000000]
graph:
  edges: [[0, 1], [0, 3], [1, 2], [1, 4], [2, 5], [3, 4], [3, 6], [4, 5], [4, 7], [5, 8], [6, 7], [7, 8]]
limits:
  v_min_m_s: 3.0
  v_max_m_s: 5.0
  omega_max_rad_s: 0.7853981633974483  # pi / 4
guidance:
  speed_m_s: 4.0          # c = (v_min + v_max) / 2
  heading_deg: 90.0       # p = [1, 0]: world +x (east)
  law: saturated          # (21)-(24)
  gain_scale: 1.0
  scale_term:             # (9) with f = arctan, gain 1, d* = each edge's own length
    shaping: arctan
    gain_per_s: 1.0
    distances_m: formation
design:
  norm_bound: 10.0        # spectral-norm bound on A, as the authors
  form: complex
initial:
  poses:                  # [east_m, north_m, heading_deg]
    - [27.3171, 24.0168, 93.906730]  # theta = 6.215
    - [22.3754, 24.3935, 65.901395]  # theta = 0.4206
    - [11.4992, 18.5184, 111.817391]  # theta = 5.9024
    - [17.2648, 15.9015, 83.456822]  # theta = 0.1142
    - [8.2521, 7.4589, 203.817224]  # theta = 4.2967
    - [13.5492, 6.8314, 167.852663]  # theta = 4.9244
    - [24.1335, 29.5832, 257.709634]  # theta = 3.3561
    - [0.8997, 16.0699, 131.269308]  # theta = 5.5629
    - [2.6122, 24.0627, 126.359060]  # theta = 5.6486
simulation:
  duration_s: 250.0
  step_s: 0.05
  integrator: rk4

# Triangle of 6 UAVs, free scale, law (2) saturated by (21)
# Setup from the authors' published code (shared/reference/paper-setup.md).
# Frame: ENU (east, north) in metres; headings are compass degrees (from north, clockwise).
# The paper's x axis is east, so its p = [1, 0] is heading 90 and its theta is 90 - heading.
# Agents are numbered from 0 (the paper numbers them from 1).
name: triangle
description: "Triangle of 6 UAVs, free scale, law (2) saturated by (21) (paper Fig. 4)"
formation:
  positions_m:
    - [0.0000000000, 0.0000000000]
    - [-8.9442719100, -4.4721359550]
    - [-8.9442719100, 4.4721359550]
    - [-17.8885438200, -8.9442719100]
    - [-17.8885438200, 0.0000000000]
    - [-17.8885438200, 8.9442719100]
graph:
  edges: [[0, 1], [0, 2], [1, 2], [1, 3], [1, 4], [2, 4], [2, 5], [3, 4], [4, 5]]
limits:
  v_min_m_s: 3.0
  v_max_m_s: 5.0
  omega_max_rad_s: 0.7853981633974483  # pi / 4
guidance:
  speed_m_s: 4.0          # c = (v_min + v_max) / 2
  heading_deg: 90.0       # p = [1, 0]: world +x (east)
  law: saturated          # (21)-(24)
  gain_scale: 1.0
  scale_term: none        # free scale: law (2)
design:
  norm_bound: 10.0        # spectral-norm bound on A, as the authors
  form: complex
initial:
  poses:                  # [east_m, north_m, heading_deg]
    - [12.9329, 6.6439, 125.448057]  # theta = 5.6645
    - [8.2202, 8.5029, 207.890954]  # theta = 4.2256
    - [10.2059, 5.5707, 341.699518]  # theta = 1.8902
    - [1.1734, 6.8453, 191.389770]  # theta = 4.5136
    - [0.7176, 11.0739, 241.821515]  # theta = 3.6334
    - [0.5700, 14.3136, 119.472107]  # theta = 5.7688
simulation:
  duration_s: 150.0
  step_s: 0.05
  integrator: rk4

# Workable flight envelope of the JSBSim J3Cub for formation flight, measured
# (see /work/shared/reference/jsbsim-notes.md): below about 23 m/s in 30-35 deg
# turns the elevator saturates; 0.15 rad/s needs 30 deg of bank at 38 m/s.
model: J3Cub
v_min_m_s: 24.0
v_max_m_s: 38.0
omega_max_rad_s: 0.15
bank_limit_deg: 35.0
bank_rate_limit_deg_s: 20.0
climb_rate_limit_m_s: 3.0
acceleration_limit_m_s2: 0.6

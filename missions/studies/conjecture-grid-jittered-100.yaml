# The paper's conjecture tested on grid-jittered-100: the saturated law (21) from 1,000 random
# starts (positions uniform in a box about twice the formation's extent, headings uniform,
# agents at least 1 m apart). Run: formation sweep missions/studies/conjecture-grid-jittered-100.yaml
# (docs/studies.md has the result).
name: conjecture-grid-jittered-100
mission: ../grid-jittered-100.yaml
model: unicycle
flights: 1000
seed: 2026
flights_per_task: 14
duration_s: 600.0
parameters:
  initial:
    east_m: [-45.0, 135.0]
    north_m: [-135.0, 45.0]
    heading_deg: [0.0, 360.0]
    min_separation_m: 1.0
record: {sample_step_s: 1.0, nonconverged_missions: true, worst_flight_figure: true}

# The paper's conjecture tested on triangle-fixed-scale: the saturated law (21) from 1,000 random
# starts (positions uniform in a box about twice the formation's extent, headings uniform,
# agents at least 1 m apart). Run: formation sweep missions/studies/conjecture-triangle-fixed-scale.yaml
# (docs/studies.md has the result).
name: conjecture-triangle-fixed-scale
mission: ../triangle-fixed-scale.yaml
model: unicycle
flights: 1000
seed: 2026
flights_per_task: 50
duration_s: 300.0
parameters:
  initial:
    east_m: [-30.0, 15.0]
    north_m: [-20.0, 20.0]
    heading_deg: [0.0, 360.0]
    min_separation_m: 1.0
record: {sample_step_s: 0.25, nonconverged_missions: true, worst_flight_figure: true}

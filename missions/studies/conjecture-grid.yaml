# The paper's conjecture tested on grid: the saturated law (21) from 1,000 random
# starts (positions uniform in a box about twice the formation's extent, headings uniform,
# agents at least 1 m apart). Run: formation sweep missions/studies/conjecture-grid.yaml
# (docs/studies.md has the result).
name: conjecture-grid
mission: ../grid.yaml
model: unicycle
flights: 1000
seed: 2026
flights_per_task: 50
duration_s: 400.0
parameters:
  initial:
    east_m: [-40.0, 20.0]
    north_m: [-40.0, 20.0]
    heading_deg: [0.0, 360.0]
    min_separation_m: 1.0
record: {sample_step_s: 0.25, nonconverged_missions: true, worst_flight_figure: true}

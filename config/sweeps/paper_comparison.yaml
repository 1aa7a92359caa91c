# The paper's comparison (section V): NACFB vs SMC vs traditional backstepping on the
# spiral scenario, disturbance seeds 0-9. `auv-nacfb sweep config/sweeps/paper_comparison.yaml`
sweep:
  name: paper_comparison
  config: []
  set: []
  controllers: [nacfb, smc, backstepping]
  seeds: {first: 0, count: 10}
  bags: true

# Issue 12's Monte Carlo: NACFB on the paper's 200 s spiral scenario, disturbance seeds 0-999,
# KPIs only. On the batched engine (core/batch/loop.py) this is ~40 s wall on 2 cores;
# `auv-nacfb sweep config/sweeps/monte_carlo_1000.yaml --dry-run` prints the plan.
sweep:
  name: monte_carlo_1000
  controllers: [nacfb]
  seeds: {first: 0, count: 1000}
  bags: false

# Robustness to the nominal inertias the controllers use: -30 %, 0, +30 %, seeds 0-9.
sweep:
  name: inertia_error
  controllers: [nacfb, smc, backstepping]
  seeds: {first: 0, count: 10}
  grid:
    controller.nominal_inertia_scale: [0.7, 1.0, 1.3]
  bags: false

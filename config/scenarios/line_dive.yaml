# A straight line diving at 12 deg, started 11.6 m off it.
/**:
  ros__parameters:
    sim:
      duration: 120.0
      initial_state: [-5.0, 10.0, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    path:
      type: line
      line: {start: [0.0, 0.0, 0.0], direction: [1.0, 1.0, 0.3]}
    guidance:
      initial_parameter: 0.0
    metrics:
      steady_window: [60.0, 120.0]

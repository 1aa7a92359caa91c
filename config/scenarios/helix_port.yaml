# A port-turning helix, tighter than the paper's spiral and descending (use over the
# defaults: auv-nacfb sim --config config/scenarios/helix_port.yaml --out runs/helix).
/**:
  ros__parameters:
    sim:
      duration: 130.0
      initial_state: [25.0, -8.0, -4.0, 0.0, -1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    path:
      type: helix
      helix: {centre: [0.0, 0.0, 0.0], radius: 30.0, pitch: 15.0, direction: port,
              start_angle: 0.0}
    guidance:
      initial_parameter: 0.0
    metrics:
      steady_window: [60.0, 130.0]

# A smooth curve through six 3D waypoints (flat list x0 y0 z0 x1 y1 z1 ...), descending
# from 5 m to 22 m depth over about 270 m.
/**:
  ros__parameters:
    sim:
      duration: 130.0
      initial_state: [-6.0, 8.0, 1.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    path:
      type: waypoints
      waypoints:
        points: [0.0, 0.0, 5.0, 50.0, 10.0, 8.0, 100.0, 50.0, 12.0, 150.0, 60.0, 16.0,
                 200.0, 30.0, 20.0, 250.0, 40.0, 22.0]
        boundary: natural
    guidance:
      initial_parameter: 0.0
    metrics:
      steady_window: [60.0, 130.0]

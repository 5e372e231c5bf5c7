# A cutting contour for the laser cell: a rectangle with a rounded corner, out-out mode,
# well inside the workspace and away from the type-II line (y ~ 0.49 m on x = 0).
/**:
  ros__parameters:
    control:
      working_mode: out-out
    trajectory:
      kind: path
      center: [0.0, 0.20]        # start point
      path: "L 0.10 0.20; L 0.10 0.30; A 0.05 0.30 1.5707963267948966; L -0.10 0.35; L -0.10 0.20; L 0.0 0.20"
      feed_rate: 0.1
    simulation:
      rate_hz: 1000.0
      duration_s: 20.0

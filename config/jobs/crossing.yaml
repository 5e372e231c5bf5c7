# config/jobs/crossing.nc placed with its centre at (0, 0.52) m: the circle reaches down to
# y = 0.48 m, across the out-out type-II position (it starts at the top, clear of it).
/**:
  ros__parameters:
    job:
      origin: [0.0, 0.52]

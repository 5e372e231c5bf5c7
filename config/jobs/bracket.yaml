# Where the sample jobs of config/jobs/ are cut: the program's origin at (-30, 620) mm in
# the mechanism frame, clear of the out-out type-II position near y = 0.5 m.
/**:
  ros__parameters:
    job:
      origin: [-0.03, 0.62]

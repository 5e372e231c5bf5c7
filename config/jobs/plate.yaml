# config/jobs/plate.dxf (a 40 x 30 mm plate: rounded outline, a hole, a slot with a spline
# edge; its DIMS and NOTES layers are not cut) placed at (-20, 620) mm, cut at 100 mm/s.
/**:
  ros__parameters:
    job:
      origin: [-0.02, 0.62]
      feed_m_s: 0.1
      dxf_skip_layers: "DIMS, NOTES"

# Sensors of the embedded world (deepsight.sim.sensors.SensorConfig; keys must match it).
# Six pinhole cameras on Bench2Drive's mounts (poses and FoVs are fixed in sensors.py),
# plus two ego-centred BEVs (docs/data_format.md, "BEV conventions").
width: 140   # camera image size; multiples of 28 suit the Qwen2.5-VL patch merger
height: 84
cameras: [CAM_FRONT, CAM_FRONT_LEFT, CAM_FRONT_RIGHT, CAM_BACK, CAM_BACK_LEFT, CAM_BACK_RIGHT]
near_m: 0.1          # near clipping plane
far_m: 120.0         # actors farther than this are not drawn
texture_m_per_px: 0.1  # ground texture resolution (finest level of its pyramid)
texture_max_px: 8192   # longest texture side; very large maps get a coarser m/px
antialias: true        # anti-aliased actor edges
siren_period_s: 0.4    # emergency lights swap every half period
bev:
  size: 128              # pixels per side, ego at (row size//2, col size//2)
  meters_per_pixel: 0.5
  route_width_m: 2.0     # width of the ego-route band (class 3)
  route_tint: true       # show the route band in rgb_top_down too
  margin_m: 50.0         # map raster beyond the outermost lane

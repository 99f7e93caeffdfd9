seed: 1
variant: standard
frames: 96
out_of_frame_views:
- '05'
- '07'
sleeve_radius_mm:
  upper: 47.97806807513615
  fore: 41.94090367974518
body_tilt_deg: 0.5450796501005628

# armcap synth --seed 1 --frames 96 --variant standard
# Subject as rendered: offsets from the head point (the triangulated face centroid), camera axes, mm.
fps: 30.0
checkerboard:
  inner_corners: [9, 6]
  square_mm: 25.0
subject:
  upper_arm_mm: 309.698
  forearm_mm: 355.191
  shoulder_from_head_mm: [196.062, 188.806, 19.24]
  torso:
    centre_from_head_mm: [6.133, 461.088, 35.514]
    radii_mm: [184.147, 105.164]
    height_mm: 599.595
  head:
    centre_from_head_mm: [0.513, -18.984, 28.185]
    radii_mm: [79.136, 96.735]
    height_mm: 224.787

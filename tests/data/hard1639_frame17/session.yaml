# armcap synth --seed 1639 --frames 120 --variant hard
# Subject as rendered: offsets from the head point (the triangulated face centroid), camera axes, mm.
fps: 30.0
checkerboard:
  inner_corners: [9, 6]
  square_mm: 35.0
subject:
  upper_arm_mm: 262.412
  forearm_mm: 352.151
  shoulder_from_head_mm: [176.432, 187.971, 22.817]
  torso:
    centre_from_head_mm: [3.743, 421.729, 42.897]
    radii_mm: [167.383, 112.376]
    height_mm: 513.1
  head:
    centre_from_head_mm: [-0.745, -18.782, 35.865]
    radii_mm: [72.017, 95.762]
    height_mm: 224.762

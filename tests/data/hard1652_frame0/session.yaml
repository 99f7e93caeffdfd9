# armcap synth --seed 1652 --frames 120 --variant hard
# Subject as rendered: offsets from the head point (the triangulated face centroid), camera axes, mm.
fps: 30.0
checkerboard:
  inner_corners: [9, 6]
  square_mm: 30.0
subject:
  upper_arm_mm: 290.33
  forearm_mm: 334.826
  shoulder_from_head_mm: [153.336, 181.14, 3.432]
  torso:
    centre_from_head_mm: [0.947, 412.367, 27.47]
    radii_mm: [147.9, 110.99]
    height_mm: 523.873
  head:
    centre_from_head_mm: [-0.105, -18.032, 29.378]
    radii_mm: [72.095, 94.074]
    height_mm: 208.793

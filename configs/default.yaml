# armcap default settings. Every tunable of every stage is here, with its unit in the key name.
# Layers merge key by key: this file <- --config FILE <- <session>/session.yaml <- --set key=value.
# Angles are in degrees here (and in the CSV); armcap works in radians inside.

fps: 30.0                        # frames per second of the recording (session.yaml sets it)

checkerboard:
  inner_corners: [9, 6]          # inner corners: columns, rows (NOT squares: a 10x7-square board is 9x6)
  square_mm: 30.0                # side of one square in mm (use 1 for a board of unknown size: lengths are then in squares)

subject:                         # body model, camera axes (x right, y down, z forward), mm
  upper_arm_mm: 290              # |SE| shoulder centre -> elbow centre
  forearm_mm: 360                # |EH| elbow centre -> hand centre
  shoulder_from_head_mm: [170, 230, 70]   # left shoulder centre minus head point
  torso:                         # elliptic cylinder, axis vertical (camera y)
    centre_from_head_mm: [0, 480, 90]
    radii_mm: [170, 110]         # half width (x), half depth (z)
    height_mm: 560               # extends +-height/2 along y about the centre
  head:
    centre_from_head_mm: [0, 0, 90]
    radii_mm: [80, 95]
    height_mm: 230
  hand_skin_offset_mm: 0         # mm: the hand's visible skin has its centre this far beyond the hand centre along the forearm (a sleeve over the hand's near end); the tracker puts the hand centre back by it. 0: the paper (the skin's centre is the hand); auto: the offset (0-12 mm) whose poses match a sample of the session's frames best (see README: it helps loose sleeves, costs close ones)
  sleeve_sag_mm: auto            # mm: a loose sleeve hangs this far below the elbow (0.3 of it at the shoulder, half at the wrist), so the arm silhouette's middle is that much lower than the arm; the tracker matches it there. auto: the sag (0-20 mm) whose poses match a sample of the session's frames best, found before an auto skin offset (README: 'A loose sleeve hangs'); 0: the paper (the silhouette is the arm)

calibration:
  min_views: 8                   # fewer usable stereo pairs than this is an error
  detector: sb_then_classic      # sb_then_classic | sb | classic (classic refines with cornerSubPix)
  drop_factor: 3.0               # drop views whose RMS reprojection error exceeds factor x median, then redo
  drop_min_px: 0.5               # ... but never drop a view whose RMS is below this many px
  joint_refinement: true         # after the stereo solve with fixed intrinsics, refine everything jointly
  fit_k3: false                  # fit the r^6 radial term too (k1 k2 p1 p2 otherwise). Only boards reaching the image corners pin it down; elsewhere it bends the lens model up to tens of px off beyond them
  workers: 0                     # processes for corner detection; 0 = one per core
  try_neighbour_boards: true     # when no board is found, try neighbouring corner counts to explain why
  subpix_window_fraction: 0.35   # cornerSubPix half-window as a fraction of the smallest corner spacing in px (stays inside the squares)
  warn_rms_px: 1.0               # warn when the stereo RMS reprojection error is above this many px

segment:
  downsample: 8                  # blob labelling runs on the image shrunk by this factor (the paper uses 8)
  min_cell_fill: 0.5             # a downsampled cell is skin when at least this fraction of its pixels are
  open_cells: true               # open the downsampled skin grid with a 3x3 cross (drops skin-coloured checks, stripes, noise)
  skin:                          # chromatic colours r = R/(R+G+B), g = G/(R+G+B)
    r_min: 0.40                  # below 0.40 pale walls under a warm camera response pass as skin
    r_max: 0.60
    g_min: 0.25
    g_max: 0.36
    min_intensity: 90            # R+G+B below this is too dark for chromaticity to mean anything
    min_relative_intensity: 0.5  # centroids leave out pixels darker than this x the blob's median R+G+B (dark hair); a hand split off the face is no darker than this x the face
    hair_relative_intensity: 0.75  # the head's top rows darker than this x its median R+G+B are hair (brown hair can be skin-coloured): left out of its centre; 0 = off
    balance_cameras: true        # apply the box in the pair's common colour response: per-camera channel gains from the two background images
    balance_max_gain: 1.15       # a factor: no channel gain goes beyond it (or below its inverse)
    adapt_to_face: true          # once a head is found in both views on a torso, the box is fitted to that face's chromaticities (per camera)
    adapt_max_widening: 0.03     # chromaticity: the fitted box stays within the default box grown by this on every side
    adapt_margin: 0.015          # chromaticity: the fitted box is the face's 5th..95th percentiles grown by this
    adapt_to_clothes: true       # with adapt_to_face: chromaticities the torso's clothes show more often than the face are not skin (a shirt of skin-coloured checks)
  head:                          # blob shape that can be a face, full-resolution px
    min_area_px: 400
    max_area_px: 40000
    max_elongation: 2.5          # ratio of the blob's principal axes
    min_fill: 0.45               # blob area / area of its moment ellipse
  hand:                          # blob shape that can be a hand, full-resolution px (keys as for head)
    min_area_px: 120
    max_area_px: 15000
    max_elongation: 6.0          # a hand seen edge-on: ~190 mm long, ~30 mm thick (3.5 lost such hands)
    min_fill: 0.35
  hand_centre: coverage          # coverage: centre of mass, each edge pixel weighed by its share of skin against the empty room; centroid: centre of mass; outline: ellipse fitted to the hand blob's own edge (not the sleeve's, not the border)
  body_template: true            # learn how the head/torso area looks (median of recent frames, moving with the head); what differs from it is arm in front of the body
  body_change_threshold: 10      # grey levels a pixel must differ from every template pixel of its 3x3 neighbourhood (noise is ~3)
  head_view_check: true          # a face whose two views' areas disagree, one of them off its own recent median, takes its centre in that view from the other view's ray at the last agreed head
  hand_on_face: true             # no hand pair? take the face out (the head's skin that looks as the body template has it) and look again: a hand in front of or touching the face
  head_area_tolerance: 0.2       # face areas (depth-corrected) agree within this fraction
  search_margin_px: 48           # search window half-size around the predicted centre, full-resolution px
  search_growth: 2.0             # the window grows by this factor after each miss, then falls back to the whole image
  forget_after_misses: 4         # after this many misses in a row a blob's track starts afresh (whole-image search)
  pair_max_reproj_px: 12.0       # a left/right blob pair is one object only if it triangulates within this many px
  min_torso_support: 0.6         # a head needs this fraction of pixels changed from the empty room where the body model puts the torso
  min_face_share: 0.35           # a head found afresh (no search window, no earlier head) needs skin over this share of subject.head's front (2 x x-radius x height) at its depth, geometric mean of both views; whole faces cover 0.55-1.0 when first found, a hand 0.13-0.39 (README: 'A face-sized head'); 0: off
  reach_tolerance_mm: 50         # a hand may lie this far beyond upper_arm_mm + forearm_mm from the shoulder
  background_threshold: 28       # |frame - background| (grey levels, after brightness normalisation) above this is foreground
  skin_change_threshold: 10      # a room pixel that was skin-coloured is the subject's skin only where it changed by more than this (grey levels, as above; camera noise level)
  skin_change_noise_factor: 3.0  # ... or by more than this many times the frame's median difference from the background (its measured noise), where that is less, well inside a dense patch of such change; 0: the fixed threshold only
  closing_kernel_px: 7           # morphological closing of the silhouette, elliptic kernel size in px
  roi_margin_mm: 120             # the arm region of interest reaches this far beyond the arm's span
  body_mask_margin_px: 4         # head and torso model outlines are grown by this much before masking

triangulate:
  max_reproj_px: 4.0             # head/hand points with a larger reprojection error are marked, not used
  refine: true                   # refine the linear (DLT) point by minimising reprojection error
  smooth_frames: 3               # each point becomes a robust quadratic in time over this many frames either side (0 = off); gaps stay gaps

track:
  cameras: both                  # both | left | right: silhouettes used for matching
  alpha_step_deg: 2.0            # elbow-circle grid step
  arm_width_px: 1                # width of the synthesised arm in equation 13 (the paper: 1 suffices)
  peak: sequence                 # sequence (best legal path over the session) | exhaustive (argmax per frame) | slope (the paper's climb from the arc's middle)
  limits:                        # Table 1, the contract's convention
    theta_s_deg: [0, 180]
    phi_s_deg: [-45, 135]
    theta_e_deg: [0, 145]
    phi_e_deg: [-90, 45]
    undefined_within_deg: 10     # phi limits are not applied within this of the poles (see the session contract)
  max_speed_deg_s: 400           # angular speed of each arm segment
  max_accel_deg_s2: 4000         # angular acceleration of each arm segment
  collision_step_mm: 20          # spacing of the points tested against torso and head
  samples_per_segment: 40        # points projected per arm segment when matching the silhouette
  temporal_tolerance_deg: 6.0    # slack per frame on the speed/acceleration limits for noise in head and hand
  body_region_value: 0.5         # score of a silhouette pixel inside the head/torso area (arm or body: unknown)
  plateau_tolerance: 0.0         # similarities this close to the maximum count as its flat top (exhaustive peak)
  match: soft                    # soft (arm pixels score by depth inside the silhouette) | binary (equation 13 as printed)
  arm_radius_mm: 50              # sleeve radius for the soft match: the depth at which an arm pixel scores 1
  prior_weight: 0.2              # weak pull of the objective towards the previous frame's alpha (0 = none)
  reach_slack_mm: 40             # within this of full reach, also try the hand slid up to this far towards the shoulder (hand depth noise); the best match wins; a hand cut by the image border in both views is also slid up to this far away from it (0 = off)
  slide_cost: 0.03               # similarity a hand slide of 20 mm costs (grows with its square): the measured hand is a measurement
  photo_weight: 0.2              # stereo cue: similarity added per unit of stereo correlation of the arm's front surface, -1..1 (0 = off: the paper's silhouette alone; needs cameras: both)
  photo_patch_px: 5              # half-size of the square patches correlated, px (5: 11 x 11)
  photo_min_contrast: 3.0        # grey-level standard deviation below which a patch is too flat to correlate
  photo_behind_mm: 100           # each point's correlation less that this far behind it along the line of sight (a shirt's broad stripes correlate near any depth; 0 = off)
  estimate: auto                 # sequence peak: best (the best legal path's own alpha) | mean (the elbow the path posterior expects: forward-backward over the same transitions) | auto (mean with one camera, best with both: measured, see README)
  mean_temperature: 0.02         # estimate mean (and auto with one camera): similarity differences are weighed as exp(difference / this)

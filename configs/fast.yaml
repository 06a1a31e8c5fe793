# The paper preset for speed: edge points 2 px apart at the closest expected distance (1.5 m;
# ~1.2 px at 2.5 m) instead of 1 px, the OpenCV image line (uint8, same maps as kornia's
# to within the tests' tolerance), and the fast path's FK and edge points through
# torch.compile (~16 s once per run; needs a C++ compiler, else it warns and runs eagerly),
# with the points of 1.5 m at every distance (body.adaptive_edge_spacing off: each distance
# level would be one more compile).
# See scripts/benchmark.py for the timings.
body:
  kind: upper17
  edge_spacing_px: 2.0
  min_distance_mm: 1500.0
  adaptive_edge_spacing: false
  fk: fused
imaging:
  shirt_hsi:
  - 200.0
  - 250.0
  - 0.35
  - 1.0
  - 0.08
  - 0.95
  skin_hsi:
  - 345.0
  - 34.0
  - 0.15
  - 0.42
  - 0.2
  - 0.98
  smooth_kernel: 3
  smooth_sigma: 0.8
  spread_kernel: 5
  spread_sigma: 1.0
  skin_opening_px: 3
  backend: opencv
blobs:
  min_area_px: 20
  max_area_px: 6000
  max_aspect: 3.5
  connectivity: 8
  max_candidates: 6
  max_epipolar_px: 4.0
  max_size_ratio: 2.0
  max_aspect_ratio_change: 2.0
  min_depth_mm: 500.0
  max_depth_mm: 6000.0
  head_min_area_fraction: 0.5
  max_hand_head_distance_mm: 1200.0
  max_prediction_distance_mm: 350.0
  row_edge_disparity: true
  hands_at_arm_ends: true
  arm_min_elongation: 3.0
  hand_length_widths: 2.5
  arm_min_torso_lengths: 0.3
  arm_shirt_gap_px: 3
  drop_border_blobs: true
cues:
  likelihood: eq6+eq9
  sigma_g: 0.15
  sigma_r: 0.15
  sigma_d_mm: 45.0
  blob_depth_weight: 1.0
  sigma_search_px: 1.0
  search_px: 5
  mu_px: 5.0
  edge_threshold: 0.5
  sample_mode: bilinear
  per_camera: true
  torso_depth: true
  torso_outlier_nats: 4.5
  sigma_torso_px: 0.3
  torso_band_mm: 250.0
  facing_weight: 0.0
  hand_matching: either
filter:
  particles: 1000
  amplification: 1.0
  annealing_layers: 1
  survival_rate: 0.5
  noise_decay: 0.7071067811865476
  estimate: above_mean
  resampling: systematic
tracker:
  seed: 0
  reference_fps: 30.0
  noise_scale: 1.0
  init_frames: 20
  init_amplification: 2.0
  init_annealing_layers: 3
  init_anchor: shirt
  init_position_sigma_mm: 120.0
  init_pelvis_below_shirt: 0.18
  init_pelvis_behind_shirt: 0.3
  init_depth_range_mm:
  - 1500.0
  - 5000.0
  init_view_fraction: 0.8
  init_view_height_mm: 300.0
  init_yaw_sigma_rad: 0.6
  init_lean_sigma_rad: 0.1
  init_neck_fraction: 0.3
  lost_confidence: 0.2
  lost_frames: 15
  confidence_blob_sigma_mm: 150.0
  adaptive_noise_mm: 0.0
  adaptive_noise_max: 3.0
  shoulder_pair_limit_rad: 0.0
  shoulder_pair_sigma_rad: 0.15
  hand_proposal_fraction: 0.4
  hand_proposal_reach_margin_mm: 150.0
  root_proposal_fraction: 0.1
  root_proposal_lateral_sigma_mm: 20.0
  turn_proposal_fraction: 0.0
  facing_face_fraction: 0.8
  facing_back_fraction: 0.55
  facing_min_radius_px: 8.0
  upright_sigma_rad: 0.2
  learn_colors: true
  partitioned: false
blob_search:
  local_search: true
  settle_frames: 5
  area_factor:
  - 4.0
  - 2.5
  - 2.5
  gate_mm: 400.0
  fallback_reach_margin_mm: 250.0
  hand_face_gap_mm: 200.0
  taken_distance_mm: 150.0
  taken_pixels_px: 4.0
  init_face_window_factor: 3.0
  init_neck_below_shirt_top: 0.1
  init_hand_reach_margin_mm: 150.0
  skin_background: true
  keep_out_radii: 2.5
  attached_to_shirt: true
  attached_radii: 2.5
  body_candidates_first: true
compute:
  device: auto
  chunk_particles: 500
  fast_chunk_points: 1100000
  compile: true
  read_ahead_frames: 8

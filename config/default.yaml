# light3dpose default configuration (every key optional; see light3dpose_ros/config.py).
estimator:
  device: cpu
  precision: auto
  model: ''
  backend: auto        # auto | torch | openvino | onnxruntime (the 2D net and the V2V)
  threads: 0           # backend threads per network; 0 = torch's count in the calling thread
  speed: auto          # auto | full | balanced | fast (docs/performance.md "Speed profiles")
  grid:
    shape: [32, 32, 16]
    voxel_size: 0.15
    center: [0.0, 0.0, 1.2]
  views2d: {backbone: mobilenet_thin, input_height: 0, input_width: 0, weights: ''}  # 0 = from speed
  decode: {peak_threshold: 0.3, nms_kernel: 3, window: 5, paf_threshold: 0.2, paf_samples: 10,
    min_joints: 8, min_score: 0.5, max_limb_length: 1.0, max_peaks: 100,
    # joints refined on / completed from the 2D heatmaps (light3dpose_ros/decode/refine.py)
    refine: true, refine_steps: [0.05, 0.015], refine_points: 7, refine_min_views: 2,
    refine_min_heat: 0.1, refine_radius: 0.25, refine_drop: true, refine_drop_views: 3,
    refine_max_unsupported: 0.5, refine_prior: 0.8, refine_paf: 1.0,
    complete: true, complete_exclusion: 0.15, complete_candidates: 40,
    # then joints seen in < 2 views from the network's 3D heatmap (score < refine_min_heat)
    complete_volume: true, complete_volume_min_heat: 0.05}
  tracker: {enabled: true, gate: 0.5, birth_frames: 2, max_missed_frames: 5, max_missed_seconds: 1.0,
    smoothing: true, min_cutoff: 0.5, beta: 2.0, d_cutoff: 4.0, joint_hold_frames: 2,
    predict: true, coast_frames: 2}
sync: {queue_size: 10, slop: 0.05, min_cameras: 0}

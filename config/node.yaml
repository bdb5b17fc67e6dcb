# Parameters of the light3dpose node (`ros2 run light3dpose node --ros-args --params-file node.yaml`,
# `light3dpose node --params-file node.yaml`). These are the defaults the node declares; change
# what you need. Parameters given as "" for a list accept a YAML list or a comma-separated string.
# Outputs: ~/markers (visualization_msgs/MarkerArray), ~/poses (geometry_msgs/PoseArray),
# /diagnostics (fps, latency, drops) -- with the default node name: /light3dpose/markers, ...
# Written from light3dpose_ros/ros/params.py by `python -m light3dpose_ros.ros.params`.
light3dpose:
  ros__parameters:
    # calibration file (our YAML, Panoptic or VoxelPose JSON); required
    calibration: ""
    # camera names to use (list or comma-separated); empty = all in the file
    cameras: ""
    # image topic per camera, same order; empty = the file's image_topic or /<camera>/image_raw (+ /compressed when compressed; a camera name starting with a digit gets cam_ in front: /cam_00_03/image_raw)
    image_topics: ""
    # CameraInfo topic per camera; empty = the file's or /<camera>/camera_info
    camera_info_topics: ""
    # subscribe to sensor_msgs/CompressedImage (JPEG/PNG) instead of Image (topics ending in /compressed always are; a topic published as the other type is followed, with a warning)
    compressed: false
    # intrinsics from CameraInfo (else the calibration file's)
    use_camera_info: true
    # sets with at least this many cameras are processed; 0 = all cameras
    min_cameras: 0
    # synchronizer queue per camera (messages)
    queue_size: 10
    # synchronizer: max stamp spread within a set (seconds)
    slop: 0.05
    # at most this many sets per second are processed (0 = as fast as possible)
    max_rate: 0.0
    # seconds between diagnostics messages
    stats_period: 1.0
    # a kind of warning repeats at most once per this many seconds per topic
    warn_interval: 5.0
    # optional light3dpose config YAML for keys these parameters do not cover
    config: ""
    # volumetric checkpoint; empty = the shipped model; 'identity' = untrained vote
    model: ""
    # cpu, cuda, cuda:1, ...
    device: "cpu"
    # auto (bf16 on CUDA / CPUs with AMX or AVX-512 BF16), fp32, bf16
    precision: "auto"
    # runs the 2D net + V2V: auto (OpenVINO on CPUs, torch on CUDA), torch, openvino, onnxruntime
    backend: "auto"
    # auto (full on CUDA / CPUs with AMX, else balanced), full, balanced, fast (int8 V2V; opt-in): 2D input size and stages, V2V precision (docs/performance.md)
    speed: "auto"
    # 2D network input width in pixels (multiple of 8); 0 = from speed
    input_width: 0
    # 2D network input height in pixels (multiple of 8); 0 = from speed
    input_height: 0
    # centre of the detection space [x, y, z] m; empty = the file's space or the config grid
    space_center: ""
    # size of the detection space [sx, sy, sz] m; empty = the file's space or the config grid
    space_size: ""
    # 3D heatmap score below which a local maximum is dropped
    peak_threshold: 0.3
    # mean 3D PAF line integral below which a limb is dropped
    paf_threshold: 0.2
    # people need at least this many joints
    min_joints: 8
    # refine joints on the views' 2D heatmaps and complete missing ones (decode/refine.py; much more precise joints, some ms per set)
    refine: true
    # stable ids + smoothing (the tracker)
    tracking: true
    # seconds a track lives without a match; 0 = auto: the config's (1 s), raised to 3x the time between results when these come slower (else no track lives long enough to be confirmed)
    track_timeout: 0.0
    # world frame of the outputs
    frame_id: "world"
    # seconds a marker stays without a refresh (0 = forever); longer than the time between results, or markers flicker
    marker_lifetime: 2.0
    # missing joints in PoseArray: skip, or nan (14 per person)
    pose_array_missing: "skip"
    # the 2D stage of the next set runs while the volumetric half of the current one does (two threads); false = one after the other
    pipelined: true

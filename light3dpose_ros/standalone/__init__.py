"""The commands that run without ROS: `video` (synchronized video files, offline) and `live`
(cameras grabbed in process), their outputs (MCAP, JSONL, TRC, C3D, overlay video) and the live
Foxglove view. Imports no rclpy."""

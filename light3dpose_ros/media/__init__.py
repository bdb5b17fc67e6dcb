"""Frames without ROS: video files (stamped from their own PTS) and live cameras (stamped at grab
time). Imports no ROS; numpy, OpenCV and PyAV only."""

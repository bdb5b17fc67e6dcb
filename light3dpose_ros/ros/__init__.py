"""ROS 2 side of light3dpose: the only package that imports rclpy and message packages.

`convert` turns Image/CompressedImage/CameraInfo into numpy and cameras, `markers` builds the
result messages, `node` is the single-process node (`light3dpose node`, `ros2 run light3dpose node`).
"""

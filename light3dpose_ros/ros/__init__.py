"""ROS 2 side of light3dpose: the only package that imports rclpy and message packages.

`messages` builds rclpy messages (the factory of the msgs/ builders, images, CameraInfo),
`mapmsg` the view node's maps, `common` what the nodes share; `node` is the single-process node
(`light3dpose node`, `ros2 run light3dpose node`), `view_node` and `fusion_node` the split pair.
The readers and result builders they share with the bag tools are in msgs/.
"""

"""Recorded data: rosbag2 reading (sqlite3 / MCAP, with recovery from damaged files), MCAP
writing, `replay` (offline inference into an MCAP + contact sheet), `play` (a bag into the live
graph) and `make-bag` (a bag from per-camera image folders).

Messages are handled as CDR bytes and rosbags-typed objects, read and built by the msgs/ code
the nodes share; rclpy is only needed by `play`.
"""

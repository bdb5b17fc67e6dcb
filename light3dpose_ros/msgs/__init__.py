"""Message code shared by the shells, ROS-free: the live nodes (ros/) and the bag tools (bags/)
read and build the same messages with it.

Readers take any object with the message's fields (rclpy or rosbags messages); builders take a
`make(msgtype, **fields)` factory (`factory.rosbags_factory`, `ros.messages.rclpy_factory`), so
live and bag outputs serialize to the same CDR bytes.
"""

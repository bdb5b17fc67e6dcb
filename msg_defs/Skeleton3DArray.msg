# All people of one synchronized camera set; header.stamp = the set's stamp,
# header.frame_id = the world frame.
std_msgs/Header header
Skeleton3D[] skeletons

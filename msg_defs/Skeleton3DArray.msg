# All people of one synchronized camera set: what light3dpose publishes on ~/skeletons.

std_msgs/Header header          # stamp: the set's stamp (its newest image); frame_id: world frame
uint16 num_cameras              # cameras whose images went into this estimate
Skeleton3D[] skeletons          # the people, in no particular order; empty = nobody seen

# One person's 3D skeleton in the world frame (metres), as light3dpose estimates it.
# joints and joint_scores follow the layout's joint order (cmu14: neck, nose, r_shoulder,
# r_elbow, r_wrist, l_shoulder, l_elbow, l_wrist, r_hip, r_knee, r_ankle, l_hip, l_knee, l_ankle).
# A missing joint has NaN coordinates and score 0.
int32 id                        # track id, -1 = untracked
float32 score                   # person score from the skeleton decoder
string layout                   # joint layout name, "cmu14"
geometry_msgs/Point[] joints
float32[] joint_scores

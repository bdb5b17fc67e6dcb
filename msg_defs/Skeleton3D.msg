# One person's 3D skeleton in the world frame (metres, z up), as light3dpose estimates it.
# The arrays have one entry per joint of `layout`, in its order; cmu14: neck, nose, r_shoulder,
# r_elbow, r_wrist, l_shoulder, l_elbow, l_wrist, r_hip, r_knee, r_ankle, l_hip, l_knee, l_ankle.

# joint_sources values
uint8 SOURCE_MISSING = 0        # not found: NaN position, score 0
uint8 SOURCE_VIEWS = 1          # seen in two or more views (multi-view heatmap peak)
uint8 SOURCE_VOLUME = 2         # seen in fewer than two views: guessed from the 3D heatmap
uint8 SOURCE_TRACKER = 3        # not found in this set: held or predicted by the tracker

int32 id                        # track id, kept while the person is tracked; -1 = untracked
float32 score                   # person score of the skeleton decoder (higher = surer)
string layout                   # joint layout name: "cmu14"
bool coasted                    # true: not detected in this set, predicted by the tracker
geometry_msgs/Point[] joints    # joint positions; a missing joint is (NaN, NaN, NaN)
float32[] joint_scores          # joint confidence, about 0..1; 0 = missing
uint8[] joint_sources           # how each joint was found (SOURCE_* above)

# light3dpose settings for real camera rigs (`light3dpose replay --config config/real_rig.yaml`,
# node parameter `config:=.../real_rig.yaml`). Keys not given keep config/default.yaml's values.
estimator:
  decode:
    # people scoring under 0.5 are not reported: on the real Panoptic demo images this removes the
    # spurious people at the edge of the space (scores 0.28-0.45; the real people score 0.74-0.93)
    min_score: 0.5

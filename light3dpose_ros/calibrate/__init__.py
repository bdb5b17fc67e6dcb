"""Rig calibration: `light3dpose calibrate board | print-board | people`.

- board.py   the target (ChArUco or chessboard): settings, detection, printable image
- render.py  board views rendered through our Camera model (tests and benchmarks)
- rig.py     intrinsics, extrinsics chained over shared views, one bundle adjustment, world frame
- people.py  extrinsics refined from people walking in the rig (2D joints, no board)
- plot.py    the rig as a PNG (top and side view)
- command.py the command line

None of these import ROS; reading a bag goes through bags/ (reader and our synchronizer).
"""

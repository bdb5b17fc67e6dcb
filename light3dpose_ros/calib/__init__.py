"""Calibration files: a rig of cameras (`rig`), read from and written to the formats of
light3dpose and other tools (`load.load_calibration` picks the reader), every camera checked by
one rule (`validate`). The camera model itself is `geometry.Camera`."""

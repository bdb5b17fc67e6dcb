"""The files motion-capture tools read: TRC (OpenSim) and C3D, from the skeletons of a run.
No ROS; `series.People` collects the sets, `trc` and `c3d` write them."""

"""Decoding of the volumetric output: sub-voxel peaks and 3D PAF skeleton assembly (no ROS)."""

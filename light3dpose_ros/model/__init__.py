"""Torch models: the 2D networks, unprojection, V2V and the volumetric network (no ROS)."""

"""Synthetic data in the space of the 2D maps: procedural poses, random rigs, the map renderer."""

"""light3dpose: real-time multi-person 3D pose estimation from calibrated camera rigs."""

__version__ = "0.1.0"

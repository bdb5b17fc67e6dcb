"""One valid calibration file of every format the package reads, from the same two cameras
(the inputs the fuzz and damaged-file tests mutate)."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import cv2
import numpy as np
import yaml

from light3dpose_ros.calib.ours import save_calibration
from light3dpose_ros.calib.rig import Calibration
from light3dpose_ros.geometry import Camera, look_at

TMP = Path(tempfile.mkdtemp(prefix="light3dpose-fuzz-"))


def _camera(i: int) -> Camera:
    R, t = look_at([4 * math.cos(i), 4 * math.sin(i), 2.0], [0, 0, 1.0])
    K = np.array([[1000.0 + i, 0, 640], [0, 1000.0, 360], [0, 0, 1]])
    return Camera(f"c{i}", K, np.array([-0.2, 0.05, 0.001, 0.0, 0.0]), R, t, 1280, 720)


CAMS = {f"c{i}": _camera(i) for i in range(2)}


def _samples() -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    save_calibration(Calibration(dict(CAMS)), TMP / "ours.yaml")
    out["ours.yaml"] = (TMP / "ours.yaml").read_bytes()
    ours = yaml.safe_load(out["ours.yaml"])
    out["ours.json"] = json.dumps(ours).encode()
    out["panoptic.json"] = json.dumps(
        {
            "cameras": [
                {
                    "name": n,
                    "K": c.K.tolist(),
                    "distCoef": c.dist.tolist(),
                    "R": c.R.tolist(),
                    "t": (c.t * 100).reshape(3, 1).tolist(),
                    "resolution": [c.width, c.height],
                }
                for n, c in CAMS.items()
            ]
        }
    ).encode()
    out["voxelpose.json"] = json.dumps(
        {
            n: {
                "R": c.R.tolist(),
                "T": (c.center * 1000).reshape(3, 1).tolist(),
                "fx": c.K[0, 0],
                "fy": c.K[1, 1],
                "cx": c.K[0, 2],
                "cy": c.K[1, 2],
                "k": [[-0.2], [0.05], [0.0]],
                "p": [[0.001], [0.0]],
            }
            for n, c in CAMS.items()
        }
    ).encode()
    out["calib.toml"] = "".join(
        f'[cam_{i}]\nname = "{n}"\nsize = [ 1280.0, 720.0]\n'
        f"matrix = {c.K.tolist()}\ndistortions = {c.dist[:4].tolist()}\n"
        f"rotation = {cv2.Rodrigues(c.R)[0].ravel().tolist()}\n"
        f"translation = {c.t.tolist()}\nfisheye = false\n\n"
        for i, (n, c) in enumerate(CAMS.items())
    ).encode()
    for which in ("intri", "extri"):
        fs = cv2.FileStorage(str(TMP / f"{which}.yml"), cv2.FILE_STORAGE_WRITE)
        fs.write("names", list(CAMS))
        for n, c in CAMS.items():
            if which == "intri":
                fs.write(f"K_{n}", c.K)
                fs.write(f"dist_{n}", c.dist.reshape(1, 5))
            else:
                fs.write(f"Rot_{n}", c.R)
                fs.write(f"T_{n}", c.t.reshape(3, 1))
        fs.release()
        out[f"{which}.yml"] = (TMP / f"{which}.yml").read_bytes()
    out["caminfo.yaml"] = yaml.safe_dump(
        {
            "image_width": 1280,
            "image_height": 720,
            "camera_name": "c0",
            "camera_matrix": {"rows": 3, "cols": 3, "data": CAMS["c0"].K.ravel().tolist()},
            "distortion_model": "plumb_bob",
            "distortion_coefficients": {"rows": 1, "cols": 5, "data": CAMS["c0"].dist.tolist()},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
            "projection_matrix": {"rows": 3, "cols": 4, "data": [0.0] * 12},
        }
    ).encode()
    out["rig_caminfo.yaml"] = yaml.safe_dump(
        {
            "cameras": {
                "c0": {
                    "camera_info_file": "caminfo.yaml",
                    "R": CAMS["c0"].R.ravel().tolist(),
                    "t": CAMS["c0"].t.tolist(),
                }
            }
        }
    ).encode()
    return out


SAMPLES = _samples()
READS_OF = {
    "intri.yml": "intri.yml",
    "extri.yml": "intri.yml",
    "caminfo.yaml": "rig_caminfo.yaml",
}  # a fuzzed file -> the file load_calibration is given

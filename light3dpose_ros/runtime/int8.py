"""The V2V in int8 for OpenVINO (the `fast` speed profile): NNCF post-training quantization of
the exported f32 network, calibrated on volumes of synthetic scenes, cached as OpenVINO IR.

Calibration data: `CALIB_SCENES` scenes of 1-10 synthetic people (synth/) on random rigs around
the grid, their detector-like maps unprojected into the estimator's own grid with 1, 3 and 5
views, the volumes the network sees at run time. The seeds are not the eval's (its scenes stay
unseen). NNCF's default preset (per-channel int8 weights, asymmetric u8 activations, bias
correction) with its overflow fix on every layer: weights in 7 bits, so that AVX2 CPUs without
VNNI (whose u8 x s8 pair sums saturate at 16 bits) compute what AVX-512 VNNI and AMX CPUs do.
Faster than f32 but less accurate than the bands of `light3dpose eval` allow, hence opt-in
(docs/performance.md, "Speed profiles"). Quantizing runs once per model and grid: later starts
read the IR.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

LOG = logging.getLogger(__name__)

INT8_VERSION = "light3dpose-int8-2"  # bump when the calibration or the recipe changes
CALIB_SCENES = 12
CALIB_VIEWS = (1, 3, 5)
CALIB_SEED = 7919


class Int8Error(RuntimeError):
    """NNCF missing or the quantization failed; the message says what to do."""


def calibration_volumes(net_cfg: Any, grid_cfg: Any) -> list[np.ndarray]:
    """(1, C, X, Y, Z) float32 volumes of synthetic scenes in the grid `grid_cfg` (see module
    doc): the inputs the V2V sees at run time, without any 2D network."""
    from ..model.features import view_features
    from ..model.unproject import stack_cameras, unproject_views
    from ..model.voxels import VoxelGrid
    from ..synth.poses import sample_scene
    from ..synth.render import NoiseConfig
    from ..synth.rigs import random_rig
    from ..synth.scenes import render_sample

    grid = VoxelGrid.from_config(grid_cfg)
    points = grid.centers("cpu")[None]
    cx, cy = float(grid.center[0]), float(grid.center[1])
    half = [min(1.8, 0.4 * s * grid.voxel_size) for s in grid.shape[:2]]
    volumes = []
    for i in range(CALIB_SCENES):
        rng = np.random.default_rng([CALIB_SEED, i])
        people = sample_scene(rng, 1 + i % 10, (cx, cy), half)
        rig = random_rig(rng, max(CALIB_VIEWS), (cx, cy))
        sample = render_sample(rng, people, rig, NoiseConfig())
        for v in CALIB_VIEWS:
            idx = list(range(v))
            heat = torch.from_numpy(np.stack([sample.heatmaps[j] for j in idx])[None]).float()
            paf = torch.from_numpy(np.stack([sample.pafs[j] for j in idx])[None]).float()
            cams = stack_cameras([sample.cameras[j] for j in idx], [sample.map_to_image[j] for j in idx])
            with torch.inference_mode():
                feats = view_features(heat, paf, cams.R, net_cfg.feature_mode)
                volumes.append(unproject_views(feats, cams, points).contiguous().numpy())
    return volumes


def quantized_ir(onnx_path: Path, net_cfg: Any, grid_cfg: Any) -> Path:
    """`<onnx stem>-int8.xml` beside the f32 ONNX (its key covers the weights and the grid),
    quantized once (see module doc) and written atomically with its .bin."""
    xml = onnx_path.with_name(f"{onnx_path.stem}-{INT8_VERSION.rsplit('-', 1)[-1]}-int8.xml")
    if xml.is_file() and xml.with_suffix(".bin").is_file():
        return xml
    try:
        import nncf
        import openvino as ov
    except ImportError as exc:
        raise Int8Error(f"the int8 V2V (estimator.speed fast) needs nncf: pip install nncf ({exc})") from exc
    LOG.info("quantizing the V2V to int8 for %s (once, about 20 s; later starts reuse it)", xml.name)
    volumes = calibration_volumes(net_cfg, grid_cfg)
    core = ov.Core()
    model = core.read_model(str(onnx_path))
    try:
        quantized = nncf.quantize(
            model,
            nncf.Dataset(volumes),
            subset_size=len(volumes),
            advanced_parameters=nncf.AdvancedQuantizationParameters(overflow_fix=nncf.OverflowFix.ENABLE),
        )
    except Exception as exc:  # nncf raises many kinds; the run goes on in f32 (caller)
        raise Int8Error(f"NNCF could not quantize {onnx_path.name}: {exc}") from exc
    tmp = Path(tempfile.mkdtemp(prefix=".int8-", dir=xml.parent))
    try:
        ov.save_model(quantized, str(tmp / xml.name), compress_to_fp16=False)
        os.replace(tmp / xml.with_suffix(".bin").name, xml.with_suffix(".bin"))
        os.replace(tmp / xml.name, xml)  # the .xml last: it marks a complete entry
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return xml

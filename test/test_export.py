"""`light3dpose export`: both ONNX files, checked in onnxruntime against torch fp32 (no ROS)."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from light3dpose_ros.cli import main
from light3dpose_ros.config import from_dict
from light3dpose_ros.estimator import Estimator
from light3dpose_ros.model.volumetric import VolumetricConfig
from light3dpose_ros.runtime import onnx_io
from light3dpose_ros.tools.export import export_all

SMALL = """estimator:
  model: identity
  grid: {shape: [8, 8, 8]}
  views2d: {input_width: 96, input_height: 64}
"""


def small_config(tmp_path):
    from light3dpose_ros.config import load_config

    path = tmp_path / "small.yaml"
    path.write_text(SMALL)
    return path, load_config(path).estimator


def test_export_writes_both_files_that_match_torch(tmp_path, capsys) -> None:
    path, cfg = small_config(tmp_path)
    out = tmp_path / "onnx"
    assert main(["export", "-o", str(out), "--config", str(path)]) == 0
    printed = capsys.readouterr().out
    assert printed.count("max abs diff") == 2
    files = sorted(p.name for p in out.iterdir())
    assert files == ["views2d_mobilenet_thin_96x64.onnx", "volumetric_v2v32_8x8x8.onnx"]
    # the 2D file takes any number of views; compare 3 views with torch here too. It is the
    # whole network (6 stages) on every CPU: `speed: auto` would run 3 of them without AMX
    cfg.speed = "full"
    est = Estimator(cfg, {})
    assert len(est.views2d.model.stages) == 6
    x = np.random.default_rng(1).uniform(0, 255, (3, 3, 64, 96)).astype(np.float32)
    got = ort.InferenceSession(str(out / files[0])).run(None, {"image": x})[0]
    with torch.inference_mode():
        ref = est.views2d.model(torch.from_numpy(x)).numpy()
    assert got.shape == (3, 57, 8, 12)
    assert np.abs(got - ref).max() <= onnx_io.PARITY_TOLERANCE
    # the volumetric file says what it is
    meta = onnx_io.metadata(out / files[1])
    assert meta[onnx_io.META_KIND] == "volumetric"
    vcfg = from_dict(VolumetricConfig, json.loads(meta[onnx_io.META_VOLUMETRIC]))
    assert vcfg == est.net_cfg
    assert json.loads(meta[onnx_io.META_GRID])["shape"] == [8, 8, 8]
    assert json.loads(onnx_io.metadata(out / files[0])[onnx_io.META_VIEWS2D])["input_width"] == 96


def test_export_writes_nothing_that_fails_its_check(tmp_path) -> None:
    _, cfg = small_config(tmp_path)
    with pytest.raises(onnx_io.ExportError, match="not written"):
        export_all(cfg, tmp_path / "onnx", tolerance=-1.0)
    assert not (tmp_path / "onnx").exists() or not list((tmp_path / "onnx").iterdir())


def test_export_errors_are_one_line(tmp_path, capsys) -> None:
    assert main(["export", "-o", str(tmp_path), "--model", str(tmp_path / "nope.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("export: ") and "nope.pt" in err and "\n" not in err

"""Lightweight OpenPose (Osokin) architecture, its strict checkpoint loader, and the Reduction module."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from light3dpose_ros.model.lightweight_openpose import (
    LightweightOpenPose,
    LightweightOpenPoseConfig,
    load_osokin_checkpoint,
)
from light3dpose_ros.model.reduction import Reduction
from light3dpose_ros.model.tfpose_weights import WeightsError


def _published_like(stages: int = 3, seed: int = 0) -> dict:
    """A checkpoint in Osokin's format with more refinement stages than inference uses."""
    torch.manual_seed(seed)
    src = LightweightOpenPose(LightweightOpenPoseConfig(num_refinement_stages=stages))
    for m in src.modules():  # non-trivial BN statistics
        if isinstance(m, torch.nn.BatchNorm2d):
            assert m.running_mean is not None and m.running_var is not None  # tracked by default
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    return {"state_dict": src.state_dict(), "optimizer": {}, "iter": 370000}


def _first_conv(block: torch.nn.Module) -> torch.nn.Conv2d:
    """The convolution a trunk block (a Sequential of conv, BN, ReLU...) opens with."""
    assert isinstance(block, torch.nn.Sequential)
    conv = block[0]
    assert isinstance(conv, torch.nn.Conv2d)
    return conv


def test_architecture_matches_the_published_model() -> None:
    model = LightweightOpenPose().eval()
    # 4.1 M parameters with one refinement stage (Osokin 2018, Table 1)
    assert 4.05e6 < sum(p.numel() for p in model.parameters()) < 4.15e6
    keys = model.state_dict().keys()
    assert {k.split(".")[0] for k in keys} == {"model", "cpm", "initial_stage", "refinement_stages"}
    assert max(int(k.split(".")[1]) for k in keys if k.startswith("model.")) == 11
    assert _first_conv(model.model[6]).stride == (1, 1)  # conv4_2/dw: stride removed
    assert _first_conv(model.model[7]).dilation == (2, 2)  # conv5_1: dilation 2
    x = torch.rand(2, 3, 64, 96) * 255
    with torch.no_grad():
        out = model(x)
        feat = model.features(x)
    assert out.shape == (2, 57, 8, 12) and feat.shape == (2, 128, 8, 12)


def test_loader_drops_extra_stages_and_loads_exactly(tmp_path: Path) -> None:
    ckpt = _published_like(stages=3)
    path = tmp_path / "checkpoint_iter_370000.pth"
    torch.save(ckpt, path)
    model = LightweightOpenPose()
    report = load_osokin_checkpoint(model, path)
    assert report.dropped_stages == [1, 2] and report.dropped_keys > 0
    assert "dropped refinement stages [1, 2]" in str(report)
    own = model.state_dict()
    for k, v in own.items():
        assert torch.equal(v, ckpt["state_dict"][k]), k
    # the same file through a DataParallel-style prefix
    prefixed = {"state_dict": {f"module.{k}": v for k, v in ckpt["state_dict"].items()}}
    again = LightweightOpenPose()
    assert load_osokin_checkpoint(again, prefixed).stripped_prefix == "module."
    x = torch.rand(1, 3, 32, 48) * 255
    with torch.no_grad():
        assert torch.equal(model.eval()(x), again.eval()(x))


def test_views2d_runs_the_lightweight_backbone(tmp_path: Path) -> None:
    import numpy as np

    from light3dpose_ros.config import Views2DConfig
    from light3dpose_ros.views2d import Views2D

    path = tmp_path / "osokin.pth"
    torch.save(_published_like(stages=2), path)
    views = Views2D(
        Views2DConfig(backbone="lightweight_openpose", weights=str(path), input_width=96, input_height=64)
    )
    assert views.pad_value == 128.0
    ((heat, paf, a),) = views([np.zeros((48, 64, 3), np.uint8)])
    assert heat.shape == (14, 8, 12) and paf.shape == (13, 2, 8, 12)
    sx, sy = 64 / 85, 48 / 64  # 64x48 letterboxed into 96x64 -> 85x64
    np.testing.assert_allclose(a, [[8 * sx, 0, 4 * sx - 0.5], [0, 8 * sy, 4 * sy - 0.5]])


def test_loader_lists_missing_unexpected_and_misshaped_keys() -> None:
    state = dict(_published_like(stages=1)["state_dict"])
    del state["cpm.align.0.weight"]
    state["cpm.extra.weight"] = torch.zeros(1)
    state["initial_stage.pafs.1.0.bias"] = torch.zeros(40)
    with pytest.raises(WeightsError) as info:
        load_osokin_checkpoint(LightweightOpenPose(), {"state_dict": state})
    msg = str(info.value)
    assert "missing: cpm.align.0.weight" in msg
    assert "unexpected: cpm.extra.weight" in msg
    assert "wrong shape: initial_stage.pafs.1.0.bias (40,) (expected (38,))" in msg


def test_loader_needs_the_state_dict_key_and_tolerates_only_bn_counters() -> None:
    with pytest.raises(WeightsError, match="'state_dict'"):
        load_osokin_checkpoint(LightweightOpenPose(), {"model": {}})
    state = {
        k: v
        for k, v in _published_like(stages=1)["state_dict"].items()
        if not k.endswith("num_batches_tracked")
    }
    load_osokin_checkpoint(LightweightOpenPose(), {"state_dict": state})  # old files lack them
    state.pop("model.0.1.running_var")
    with pytest.raises(WeightsError, match=r"missing: model\.0\.1\.running_var"):
        load_osokin_checkpoint(LightweightOpenPose(), {"state_dict": state})


def test_reduction_maps_backbone_features_to_n_feats() -> None:
    red = Reduction(864, 32)
    assert sum(p.numel() for p in red.parameters()) < 50_000
    x = torch.rand(2, 864, 23, 41, requires_grad=True)
    y = red(x)
    assert y.shape == (2, 32, 23, 41) and (y >= 0).all()
    y.sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(p.grad is not None for p in red.parameters())
    depthwise = [m for m in red.modules() if isinstance(m, torch.nn.Conv2d) and m.groups == 32]
    assert len(depthwise) == 3

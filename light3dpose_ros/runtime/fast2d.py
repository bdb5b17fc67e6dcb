"""mobilenet_thin rewritten for CPU runtimes: the same function without the 921-channel concats.

Stages 2-6 of the network start with a depthwise + pointwise pair on
concat[PAFs (38), heatmaps (19), features (864)]. Both convolutions are linear, so the pair on
the concat equals the sum of the pair on the 57 small channels and the pair on the 864 feature
channels. Written that way, the runtime never copies the 921-channel concat (OpenVINO's
reference concat in bf16) and its depthwise kernels run on aligned channel counts (864 = 27 x
32), which saves CPU time in OpenVINO bf16 (docs/performance.md, "Backends").
The result equals the original network's up to float summation order (about 3e-6 in fp32).
Used for the backends' ONNX; `light3dpose export` writes the network as it is.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ..model.mobilenet_thin import MobileNetThin, SeparableConv


class SplitSeparable(nn.Module):
    """A stride-1 SeparableConv on concat[small, feat], computed as a sum over the two parts."""

    def __init__(self, layer: Any, n_small: int) -> None:
        super().__init__()
        assert isinstance(layer, SeparableConv) and not layer.pre_pad
        dw, pw = layer.dw, layer.pw
        assert isinstance(dw, nn.Conv2d) and pw.bias is not None
        n_feat = pw.in_channels - n_small
        kernel, pad = layer.kernel, layer.kernel // 2

        def depthwise(n: int) -> nn.Conv2d:
            return nn.Conv2d(n, n, kernel, 1, pad, groups=n, bias=False)

        self.dw_small, self.dw_feat = depthwise(n_small), depthwise(n_feat)
        self.pw_small = nn.Conv2d(n_small, pw.out_channels, 1)
        self.pw_feat = nn.Conv2d(n_feat, pw.out_channels, 1, bias=False)
        with torch.no_grad():
            self.dw_small.weight.copy_(dw.weight[:n_small])
            self.dw_feat.weight.copy_(dw.weight[n_small:])
            self.pw_small.weight.copy_(pw.weight[:, :n_small])
            self.pw_feat.weight.copy_(pw.weight[:, n_small:])
            self.pw_small.bias.copy_(pw.bias)  # type: ignore[union-attr]
        self.relu = layer.relu

    def forward(self, small: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        x = self.pw_feat(self.dw_feat(feat)) + self.pw_small(self.dw_small(small))
        return F.relu(x) if self.relu else x


class SplitBranch(nn.Module):
    """A stage branch whose first layer is split (SplitSeparable), the rest as it was."""

    def __init__(self, layers: Any, n_small: int) -> None:
        super().__init__()
        self.first = SplitSeparable(layers[0], n_small)
        self.rest = layers[1:]

    def forward(self, small: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        return self.rest(self.first(small, feat))


class SplitMobileNetThin(nn.Module):
    """MobileNetThin (a copy) with stages 2-6 split as in the module docstring; same forward."""

    def __init__(self, model: MobileNetThin) -> None:
        super().__init__()
        net = copy.deepcopy(model).float().eval()
        n_small = net.cfg.num_pafs + net.cfg.num_heatmaps
        self.trunk, self.stage1 = net.trunk, net.stages[0]
        later: list[Any] = list(net.stages[1:])
        self.pafs = nn.ModuleList(SplitBranch(s.paf.layers, n_small) for s in later)
        self.heats = nn.ModuleList(SplitBranch(s.heat.layers, n_small) for s in later)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feat = self.trunk(x)  # (N, 864, h, w)
        paf, heat = self.stage1(feat)  # (N, 38, h, w), (N, 19, h, w)
        for paf_branch, heat_branch in zip(self.pafs, self.heats):
            small = torch.cat([paf, heat], dim=1)  # (N, 57, h, w)
            paf, heat = paf_branch(small, feat), heat_branch(small, feat)
        return torch.cat([heat, paf], dim=1)  # (N, 57, h, w)


def for_runtime(model: nn.Module) -> nn.Module:
    """The graph to hand a runtime: split mobilenet_thin, any other network as it is."""
    return SplitMobileNetThin(model) if isinstance(model, MobileNetThin) else model

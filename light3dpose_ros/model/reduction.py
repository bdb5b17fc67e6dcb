"""The paper's Reduction module: backbone features -> N_feats channels (learned-feature mode).

"Essentially a residual module composed of three depth-wise convolutions + ReLUs", borrowed from
Osokin's CPM: a 1x1 alignment to N_feats, a residual branch of three depthwise-separable blocks
(depthwise 3x3 + ReLU, pointwise 1x1 + ReLU), then a 3x3 convolution + ReLU. It is the only
trainable part before unprojection, so it is small (~40 k parameters for 864 -> 32).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _separable(c: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c, c, 3, padding=1, groups=c, bias=False),
        nn.ReLU(inplace=True),
        nn.Conv2d(c, c, 1, bias=False),
        nn.ReLU(inplace=True),
    )


class Reduction(nn.Module):
    """(N, in_channels, h, w) -> (N, out_channels, h, w), same spatial size."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.align = nn.Conv2d(in_channels, out_channels, 1)
        self.trunk = nn.Sequential(*(_separable(out_channels) for _ in range(3)))
        self.out = nn.Conv2d(out_channels, out_channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.align(x))
        return F.relu(self.out(x + self.trunk(x)))

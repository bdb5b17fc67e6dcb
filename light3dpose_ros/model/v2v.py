"""V2V-PoseNet's volumetric encoder-decoder (Moon et al. 2018), at full input resolution.

Widths: the original V2V32 channel plan is 16 -> 32 (front, back) and 64 -> 128 (encoder); V2V64
(the paper's) and V2V96 replace every 32 with the width, 16 with width // 2 and 64 with
max(64, width). Unlike Moon et al. there is no front pooling (as in learnable-triangulation's
variant), so the output has the input's spatial size. The encoder pools `depth` times (default
2, Moon's encoder): every grid dimension must be divisible by 2 ** depth (4 by default; both
named grids, 32x32x16 and 64x64x32, qualify). Cost note: at full resolution the front 7^3 conv
is about half of V2V32's FLOPs on 53 input channels; `front_kernel=3` is the cheap variant.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn

V2V_WIDTHS = (32, 64, 96)


class Basic3D(nn.Sequential):
    """Conv3d + BatchNorm + ReLU, 'same' padding."""

    def __init__(self, cin: int, cout: int, k: int) -> None:
        super().__init__(nn.Conv3d(cin, cout, k, padding=k // 2), nn.BatchNorm3d(cout), nn.ReLU(inplace=True))


class Res3D(nn.Module):
    """Two 3x3x3 conv-BN layers with an identity (or 1x1x1) skip."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv3d(cin, cout, 3, padding=1),
            nn.BatchNorm3d(cout),
            nn.ReLU(inplace=True),
            nn.Conv3d(cout, cout, 3, padding=1),
            nn.BatchNorm3d(cout),
        )
        self.skip = (
            nn.Identity() if cin == cout else nn.Sequential(nn.Conv3d(cin, cout, 1), nn.BatchNorm3d(cout))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.skip(x))


class Up3D(nn.Sequential):
    """2x transposed-conv upsampling + BN + ReLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(
            nn.ConvTranspose3d(cin, cout, 2, stride=2), nn.BatchNorm3d(cout), nn.ReLU(inplace=True)
        )


class EncoderDecoder(nn.Module):
    """Hourglass: per level pool -> Res, then Res + upsample back, with a Res skip per level."""

    def __init__(self, channels: list[int]) -> None:
        super().__init__()
        pairs = list(itertools.pairwise(channels))
        self.down = nn.ModuleList(Res3D(a, b) for a, b in pairs)
        self.skips = nn.ModuleList(Res3D(a, a) for a, _ in pairs)
        self.mid = Res3D(channels[-1], channels[-1])
        self.dec = nn.ModuleList(Res3D(b, b) for _, b in pairs)
        self.up = nn.ModuleList(Up3D(b, a) for a, b in pairs)
        self.pool = nn.MaxPool3d(2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for down, skip in zip(self.down, self.skips):
            skips.append(skip(x))
            x = down(self.pool(x))
        x = self.mid(x)
        for i in reversed(range(len(self.up))):
            x = self.up[i](self.dec[i](x)) + skips[i]
        return x


class V2V(nn.Module):
    """(B, in_channels, X, Y, Z) -> (B, out_channels, X, Y, Z); X, Y, Z divisible by
    `total_pooling` = 2 ** depth."""

    def __init__(
        self, in_channels: int, out_channels: int, width: int = 32, depth: int = 2, front_kernel: int = 7
    ) -> None:
        super().__init__()
        if width < 2 or depth < 1:
            raise ValueError(f"V2V: width must be >= 2 and depth >= 1, got {width}, {depth}")
        half, wide = max(1, width // 2), max(64, width)
        enc = [width, wide] + [max(128, wide)] * (depth - 1)
        self.total_pooling = 2**depth
        self.front = nn.Sequential(
            Basic3D(in_channels, half, front_kernel),
            Res3D(half, width),
            Res3D(width, width),
            Res3D(width, width),
        )
        self.encdec = EncoderDecoder(enc)
        self.back = nn.Sequential(Res3D(width, width), Basic3D(width, width, 1), Basic3D(width, width, 1))
        self.head = nn.Conv3d(width, out_channels, 1)

    @property
    def front_conv(self) -> nn.Conv3d:
        """The first convolution (front_kernel^3)."""
        basic = self.front[0]
        assert isinstance(basic, Basic3D)
        conv = basic[0]
        assert isinstance(conv, nn.Conv3d)
        return conv

    def check_shape(self, shape: tuple[int, ...]) -> None:
        if any(int(s) % self.total_pooling for s in shape):
            raise ValueError(
                f"V2V: grid dims {tuple(shape)} must be divisible by {self.total_pooling} (2 ** depth)"
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.check_shape(x.shape[2:])
        return self.head(self.back(self.encdec(self.front(x))))

"""The volumetric network: unprojected features (B, C, X, Y, Z) -> heatmaps + 3D PAFs, and its
checkpoint file (the config travels inside, so a file alone rebuilds its model).

Output channels: 14 joint heatmaps, then 13 limbs x (x, y, z) PAF components, limb-major:
channel 14 + 3 * limb + k.

With `residual` (default) and as many input as output channels (the "paf3d" features), the net
is out = skip(x) + v2v(x) with skip a 1x1x1 conv initialised to the identity and the V2V head
zero-initialised: the untrained model returns its input, the mean-over-views "vote" of the 2D
maps, and training only refines it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..config import ConfigError, GridConfig, from_dict, to_dict
from ..layout import NUM_JOINTS, NUM_LIMBS
from .features import num_features
from .v2v import V2V

CHECKPOINT_FORMAT = "light3dpose-volumetric-1"


class CheckpointError(ValueError):
    """A volumetric checkpoint that cannot be loaded; the message names the file and keys."""


@dataclass
class VolumetricConfig:
    """Everything that fixes the volumetric model's shape."""

    feature_mode: str = "paf3d"  # "paf3d" | "pafmag" | "heat" | "raw2d" | "learned"
    in_channels: int = 0  # 0 = num_features(feature_mode); required for "learned"
    v2v_width: int = 32  # 32 (V2V32), 64 (the paper's V2V64), 96
    v2v_depth: int = 2  # encoder poolings: grid dims divisible by 2 ** depth
    v2v_front_kernel: int = 7  # Moon's 7^3 front conv; 3 is ~13x cheaper there
    n_joints: int = NUM_JOINTS
    n_limbs: int = NUM_LIMBS
    residual: bool = True  # identity skip when in == out channels (see module doc)
    grid: GridConfig = field(default_factory=GridConfig)

    @property
    def grid_divisor(self) -> int:
        """Every grid size must be a multiple of this (V2V pools 2x, v2v_depth times)."""
        return 2 ** int(self.v2v_depth)

    def __post_init__(self) -> None:
        if self.in_channels == 0:
            if self.feature_mode == "learned":
                raise ValueError("VolumetricConfig: feature_mode 'learned' needs in_channels")
            self.in_channels = num_features(self.feature_mode)

    @property
    def out_channels(self) -> int:
        return self.n_joints + 3 * self.n_limbs

    @property
    def has_skip(self) -> bool:
        return self.residual and self.in_channels == self.out_channels


class VolumetricNet(nn.Module):
    """(B, in_channels, X, Y, Z) -> (B, n_joints + 3 n_limbs, X, Y, Z)."""

    def __init__(self, cfg: VolumetricConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.v2v = V2V(cfg.in_channels, cfg.out_channels, cfg.v2v_width, cfg.v2v_depth, cfg.v2v_front_kernel)
        self.skip: nn.Conv3d | None = None
        if cfg.has_skip:
            self.skip = skip = nn.Conv3d(cfg.in_channels, cfg.out_channels, 1)
            head = self.v2v.head
            assert skip.bias is not None and head.bias is not None  # both convs are built with bias
            with torch.no_grad():
                skip.weight.zero_()
                skip.weight[:, :, 0, 0, 0].copy_(torch.eye(cfg.out_channels))
                skip.bias.zero_()
                head.weight.zero_()
                head.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.v2v(x)
        return out + self.skip(x) if self.skip is not None else out

    def split(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 14 + 39, ...) -> heatmaps (B, 14, ...), PAFs (B, 13, 3, ...)."""
        J, L = self.cfg.n_joints, self.cfg.n_limbs
        return out[:, :J], out[:, J:].reshape(out.shape[0], L, 3, *out.shape[2:])


def with_front_kernel(net: VolumetricNet, kernel: int) -> VolumetricNet:
    """The same model with a front convolution of `kernel`^3: a warm start for training a
    cheaper (or wider) front from trained weights. Every other weight is copied. Each front
    filter is cropped (or zero-padded) around its centre and scaled (at most 4x either way) so
    that its response to a constant input stays the same."""
    from dataclasses import replace

    cfg = replace(net.cfg, v2v_front_kernel=int(kernel))
    out = VolumetricNet(cfg).to(next(net.parameters()).device)
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    key = "v2v.front.0.0.weight"  # Basic3D's Conv3d, the first layer of the V2V
    old, size = state[key], out.state_dict()[key].shape[-1]
    have = old.shape[-1]
    if size <= have:
        a = (have - size) // 2
        new = old[..., a : a + size, a : a + size, a : a + size].clone()
        total = old.sum(dim=(1, 2, 3, 4), keepdim=True)
        kept = new.sum(dim=(1, 2, 3, 4), keepdim=True)
        ring = old.clone()
        ring[..., a : a + size, a : a + size, a : a + size] = 0
        outside = ring.abs().amax(dim=(1, 2, 3, 4), keepdim=True) > 0  # else nothing is cut
        usable = outside & (kept.abs() > 1e-3 * total.abs().clamp_min(1e-12))
        new *= torch.where(usable, total / kept, torch.ones_like(kept)).clamp(0.25, 4.0)
    else:
        a = (size - have) // 2
        new = torch.zeros(out.state_dict()[key].shape, dtype=old.dtype, device=old.device)
        new[..., a : a + have, a : a + have, a : a + have] = old
    state[key] = new
    out.load_state_dict(state, strict=True)
    return out


def save_checkpoint(
    path: str | Path,
    net: VolumetricNet,
    cfg: VolumetricConfig | None = None,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write weights + config (+ plain-data `extra`: step, metrics, ...) to one file."""
    cfg = cfg or net.cfg
    state = {k: v.detach().cpu() for k, v in net.state_dict().items()}
    from ..outfiles import atomic_output

    with atomic_output(path) as tmp:  # an existing checkpoint is replaced only by a whole one
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "config": to_dict(cfg),
                "state_dict": state,
                "extra": dict(extra or {}),
            },
            str(tmp),
        )


def load_checkpoint(
    path: str | Path, device: Any = "cpu"
) -> tuple[VolumetricNet, VolumetricConfig, dict[str, Any]]:
    """Rebuild the model from a file written by `save_checkpoint`; strict, with a clear error."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    from .checkpoints import UnreadableCheckpoint, load_weights_only

    try:
        blob = load_weights_only(path)
    except UnreadableCheckpoint as exc:
        raise CheckpointError(str(exc)) from exc
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        got = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(f"{path}: expected format {CHECKPOINT_FORMAT!r}, got {got!r}")
    try:
        cfg = from_dict(VolumetricConfig, blob["config"], f"{path} [config]")
    except (ConfigError, KeyError, ValueError) as exc:
        raise CheckpointError(f"{path}: bad config: {exc}") from exc
    net = VolumetricNet(cfg)
    state = blob.get("state_dict", {})
    own = net.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"{path}: weights do not match the config's model: {len(missing)} missing "
            f"{missing[:5]}, {len(unexpected)} unexpected {unexpected[:5]}, {len(wrong)} of "
            f"wrong shape {[(k, tuple(state[k].shape), tuple(own[k].shape)) for k in wrong[:5]]}"
        )
    net.load_state_dict(state, strict=True)
    return net.to(device), cfg, dict(blob.get("extra", {}))

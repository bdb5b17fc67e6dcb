"""Synthetic training/evaluation samples: people + a rig + rendered 2D maps, batched as tensors.

One sample is a scene in a detection space S larger than the voxel cube C: people are spread over
S, the rig looks at S, and C sits at a random place inside S (the paper's random cube embedding;
a fresh placement for every sample). The scene is then moved so that C is the model's canonical
grid, and rotated by 0/90/180/270 degrees about the vertical axis through the cube's centre (the
paper's rotation augmentation). Maps are rendered on the fly: no dataset files.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from ..config import GridConfig
from ..geometry import Camera
from ..layout import NUM_JOINTS, NUM_LIMBS
from ..letterbox import FULL_INPUT
from .poses import sample_scene
from .render import NoiseConfig, render_view_full
from .rigs import panoptic_rig, random_rig, rotate_rig_z


@dataclass
class SceneConfig:
    """How training/eval scenes are drawn."""

    views: tuple[int, int] = (1, 10)  # number of cameras per sample (inclusive)
    people: tuple[int, int] = (1, 10)  # number of people per sample (inclusive)
    panoptic_prob: float = 0.25  # use a real Panoptic HD rig (when the data is there)
    space_half: tuple[float, float] = (1.5, 3.2)  # half-size of S in x and y (uniform range, m)
    cube_offset: float = 1.2  # max |offset| of the cube centre from S's (m, x/y)
    cube_on_person: float = 0.85  # probability to centre the cube near a person
    rotate: bool = True  # random 90-degree rotations about z
    ghost_prob: float = 1.0  # draw a ghost person for false positives
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    input_size: tuple[int, int] = FULL_INPUT


@dataclass
class Sample:
    """One scene: GT joints (P, 14, 3) in the canonical-cube frame, its cameras and their maps."""

    joints: np.ndarray
    cameras: list[Camera]
    heatmaps: np.ndarray  # (V, 14, h, w)
    pafs: np.ndarray  # (V, 13, 2, h, w)
    map_to_image: np.ndarray  # (V, 2, 3)
    keypoints: np.ndarray | None = None  # (V, P, 14, 2) the detector's noisy pixels per person
    peaks: np.ndarray | None = None  # (V, P, 14) their peak heights (0 = not reported)


def _shift_rig(cameras: Sequence[Camera], d: np.ndarray) -> list[Camera]:
    """The rig in a frame moved by -d (X' = X - d)."""
    return [Camera(c.name, c.K, c.dist, c.R, c.t + c.R @ d, c.width, c.height) for c in cameras]


def _rot_z(k: int) -> np.ndarray:
    a = k * np.pi / 2
    c, s = np.round(np.cos(a)), np.round(np.sin(a))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def draw_scene(
    rng: np.random.Generator,
    cfg: SceneConfig,
    grid: GridConfig,
    num_views: int | None = None,
    num_people: int | None = None,
    rig: Sequence[Camera] | None = None,
) -> tuple[np.ndarray, list[Camera]]:
    """People (P, 14, 3) and cameras, moved so that the cube is `grid` (and maybe rotated)."""
    V = int(rng.integers(cfg.views[0], cfg.views[1] + 1)) if num_views is None else num_views
    P = int(rng.integers(cfg.people[0], cfg.people[1] + 1)) if num_people is None else num_people
    cams = list(rig) if rig is not None else None
    space_c = np.zeros(2)
    if cams is None and rng.random() < cfg.panoptic_prob:
        cams = panoptic_rig(rng, V)  # the Panoptic dome is centred near the origin
    if cams is None:
        space_c = rng.uniform(-3.0, 3.0, 2)
        cams = random_rig(rng, V, tuple(space_c))
    half = rng.uniform(*cfg.space_half, 2)
    people = sample_scene(rng, P, tuple(space_c), tuple(half))
    if len(people) and rng.random() < cfg.cube_on_person:
        pick = people[int(rng.integers(len(people)))]
        cube_xy = pick[[8, 11], :2].mean(0) + rng.uniform(-0.6, 0.6, 2)
    else:
        cube_xy = space_c + rng.uniform(-cfg.cube_offset, cfg.cube_offset, 2)
    d = np.array([cube_xy[0] - grid.center[0], cube_xy[1] - grid.center[1], 0.0])
    people = people - d
    cams = _shift_rig(cams, d)
    if cfg.rotate:
        k = int(rng.integers(4))
        if k:
            c = np.array([grid.center[0], grid.center[1], 0.0])
            people = (people - c) @ _rot_z(k).T + c
            cams = rotate_rig_z(cams, k * np.pi / 2, (grid.center[0], grid.center[1]))
    return people, cams


def render_sample(
    rng: np.random.Generator,
    people: np.ndarray,
    cameras: Sequence[Camera],
    noise: NoiseConfig,
    ghosts: np.ndarray | None = None,
    input_size: tuple[int, int] = FULL_INPUT,
) -> Sample:
    """Render every camera's maps of the people (with `noise`)."""
    views = [render_view_full(rng, cam, people, noise, ghosts, input_size) for cam in cameras]
    return Sample(
        people,
        list(cameras),
        *(
            np.stack([getattr(r, k) for r in views])
            for k in ("heatmaps", "pafs", "map_to_image", "keypoints", "peaks")
        ),
    )


def draw_sample(
    rng: np.random.Generator,
    cfg: SceneConfig,
    grid: GridConfig,
    num_views: int | None = None,
    num_people: int | None = None,
) -> Sample:
    """A fresh random training sample."""
    people, cams = draw_scene(rng, cfg, grid, num_views, num_people)
    ghosts = None
    if cfg.noise.enabled and rng.random() < cfg.ghost_prob:
        ghosts, _ = draw_scene(rng, cfg, grid, 1, 1)
    return render_sample(rng, people, cams, cfg.noise, ghosts, cfg.input_size)


def collate(samples: Sequence[Sample], device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
    """Pad views and people and stack: maps (B, V, ...), cameras (B, V, ...), view_mask (B, V),
    joints (B, P, 14, 3) NaN-padded."""
    B = len(samples)
    V = max(len(s.cameras) for s in samples)
    P = max(1, max(len(s.joints) for s in samples))
    h, w = samples[0].heatmaps.shape[-2:]
    heat = np.zeros((B, V, NUM_JOINTS, h, w), np.float32)
    paf = np.zeros((B, V, NUM_LIMBS, 2, h, w), np.float32)
    K = np.tile(np.eye(3), (B, V, 1, 1))
    dist = np.zeros((B, V, 5))
    R = np.tile(np.eye(3), (B, V, 1, 1))
    t = np.zeros((B, V, 3))
    t[..., 2] = 1.0
    A = np.tile(np.array([[1.0, 0, 0], [0, 1.0, 0]]), (B, V, 1, 1))
    size = np.ones((B, V, 2))
    mask = np.zeros((B, V), bool)
    joints = np.full((B, P, NUM_JOINTS, 3), np.nan)
    for b, s in enumerate(samples):
        n = len(s.cameras)
        heat[b, :n], paf[b, :n], A[b, :n] = s.heatmaps, s.pafs, s.map_to_image
        for v, c in enumerate(s.cameras):
            K[b, v], dist[b, v], R[b, v], t[b, v] = c.K, c.dist, c.R, c.t
            size[b, v] = (c.width, c.height)
        mask[b, :n] = True
        joints[b, : len(s.joints)] = s.joints
    f32 = lambda x: torch.as_tensor(x, dtype=torch.float32, device=device)  # noqa: E731
    return {
        "heatmaps": f32(heat),
        "pafs": f32(paf),
        "K": f32(K),
        "dist": f32(dist),
        "R": f32(R),
        "t": f32(t),
        "map_to_image": f32(A),
        "image_size": f32(size),
        "view_mask": torch.as_tensor(mask, device=device),
        "joints": f32(joints),
    }

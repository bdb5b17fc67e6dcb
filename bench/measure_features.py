"""Which view-invariant input features? A measurement on synthetic scenes (docs/features.md).

Renders ideal CMU14 2D maps (Gaussian heatmaps, unit-vector PAFs at stride 8) of template people
seen by random rigs, unprojects them with each feature mode, and measures at the GT limb voxels
(voxels inside the 3D PAF target):
- cos: cosine between the unprojected "paf3d" vector and the GT 3D limb direction,
- AUC: how well the feature's per-voxel strength (|paf3d| or the mean PAF magnitude) separates
  GT limb voxels from all other voxels of that limb channel (1 = perfectly, 0.5 = chance),
and the people an untrained (identity-start) VolumetricNet decodes from "paf3d" features alone.

Usage: python -m bench.measure_features [--scenes 6] [--device cpu]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from scipy.stats import rankdata

from light3dpose_ros.decode.skeletons import decode
from light3dpose_ros.eval.metrics import evaluate
from light3dpose_ros.geometry import Camera, look_at
from light3dpose_ros.layout import CMU14_LIMBS
from light3dpose_ros.layout import STANDING_TEMPLATE as TEMPLATE
from light3dpose_ros.letterbox import FULL_INPUT, STRIDE
from light3dpose_ros.model.features import view_features
from light3dpose_ros.model.targets import make_targets
from light3dpose_ros.model.unproject import unproject
from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet
from light3dpose_ros.model.voxels import CPU_GRID

W, H = FULL_INPUT


def scene_people(n: int, rng: np.random.Generator) -> np.ndarray:
    out: list[np.ndarray] = []
    while len(out) < n:
        c = rng.uniform(-1.6, 1.6, 2)
        if any(np.linalg.norm(c - p[0, :2]) < 1.0 for p in out):
            continue
        yaw = rng.uniform(0, 2 * np.pi)
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        body = TEMPLATE * rng.uniform(0.9, 1.1) + rng.normal(0, 0.04, TEMPLATE.shape)
        body[[4, 7]] += rng.normal(0, 0.15, (2, 3))  # arms somewhere
        out.append(body @ Rz.T + [c[0], c[1], 0.0])
    return np.stack(out)


def rig(n: int, rng: np.random.Generator) -> list[Camera]:
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + rng.uniform(-0.4, 0.4)
        eye = [4.5 * np.cos(a), 4.5 * np.sin(a), rng.uniform(1.5, 3.0)]
        R, t = look_at(eye, [0, 0, 1.0])
        K = np.array([[450.0, 0, W / 2], [0, 450.0, H / 2], [0, 0, 1]])
        cams.append(Camera(f"c{i}", K, np.zeros(5), R, t, W, H))
    return cams


def render(people: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Ideal maps (14, h, w), (13, 2, h, w): Gaussians (sigma 1 map px), unit PAFs (1 px wide)."""
    h, w = H // STRIDE, W // STRIDE
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    pix = np.stack([uu, vv], -1).astype(np.float64)
    heat = np.zeros((14, h, w))
    paf = np.zeros((13, 2, h, w))
    cnt = np.zeros((13, h, w))
    for p in people:
        uv, front = cam.project(p)
        m = (uv - (STRIDE - 1) / 2) / STRIDE
        for j in range(14):
            if front[j]:
                heat[j] = np.maximum(heat[j], np.exp(-((pix - m[j]) ** 2).sum(-1) / 2.0))
        for l, (a, b) in enumerate(CMU14_LIMBS):
            d = m[b] - m[a]
            L = np.linalg.norm(d)
            if L < 1e-6 or not (front[a] and front[b]):
                continue
            u = d / L
            rel = pix - m[a]
            along = rel @ u
            perp = np.abs(rel[..., 0] * u[1] - rel[..., 1] * u[0])
            inside = (along >= -1) & (along <= L + 1) & (perp <= 1.0)
            paf[l, :, inside] += u
            cnt[l, inside] += 1
    return heat, paf / np.maximum(cnt, 1)[:, None]


def auc(score: np.ndarray, positive: np.ndarray) -> float:
    r = rankdata(score)
    n1, n0 = positive.sum(), (~positive).sum()
    return float((r[positive].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    torch.set_num_threads(2)
    rng = np.random.default_rng(0)
    grid, dev = CPU_GRID, torch.device(args.device)
    pts = grid.centers(device=dev)[None]
    net = VolumetricNet(VolumetricConfig(v2v_width=8)).to(dev).eval()
    rows = []
    print(
        "views people | paf3d cos mean  cos>0.7 | AUC |paf3d|  AUC |paf| mag | identity-net "
        "decode: found/GT  MPJPE"
    )
    for _scene in range(args.scenes):
        n_views, n_people = int(rng.integers(2, 7)), int(rng.integers(1, 5))
        people, cams = scene_people(n_people, rng), rig(n_views, rng)
        maps = [render(people, c) for c in cams]
        heat = torch.tensor(np.stack([m[0] for m in maps]), dtype=torch.float32)[None]
        paf = torch.tensor(np.stack([m[1] for m in maps]), dtype=torch.float32)[None]
        cam = {
            k: torch.tensor(np.stack([getattr(c, k) for c in cams]), dtype=torch.float32)[None]
            for k in ("K", "dist", "R", "t")
        }
        A = torch.tensor([[STRIDE, 0, (STRIDE - 1) / 2], [0, STRIDE, (STRIDE - 1) / 2]])
        A = A.expand(1, n_views, 2, 3)
        size = torch.tensor([W, H], dtype=torch.float32).expand(1, n_views, 2)
        vols = {}
        for mode in ("paf3d", "pafmag"):
            f = view_features(heat, paf, cam["R"], mode).to(dev)
            vols[mode] = unproject(
                f,
                cam["K"].to(dev),
                cam["dist"].to(dev),
                cam["R"].to(dev),
                cam["t"].to(dev),
                A.to(dev),
                size.to(dev),
                None,
                pts,
            )[0].cpu()
        _, gt_paf = make_targets(torch.tensor(people[None], dtype=torch.float32), grid, 0.15, 0.15)
        gp = gt_paf[0].reshape(13, 3, -1)
        p3 = vols["paf3d"][14:].reshape(13, 3, -1)
        mag = vols["pafmag"][14:].reshape(13, -1)
        pos = gp.norm(dim=1) > 0.5  # (13, N)
        cos = ((p3 * gp).sum(1) / (p3.norm(dim=1) * gp.norm(dim=1) + 1e-9))[pos].numpy()
        n3 = p3.norm(dim=1).numpy()
        a3 = np.mean([auc(n3[l], pos[l].numpy()) for l in range(13)])
        am = np.mean([auc(mag[l].numpy(), pos[l].numpy()) for l in range(13)])
        with torch.no_grad():
            out = net(vols["paf3d"][None].to(dev))[0]
        res = evaluate([decode(out, grid)], [people])
        rows.append(
            (cos.mean(), (cos > 0.7).mean(), a3, am, res["n_pred"] - res["false"], n_people, res["mpjpe"])
        )
        print(
            f"{n_views:5d} {n_people:6d} | {cos.mean():14.3f} {(cos > 0.7).mean():8.3f} | "
            f"{a3:11.3f}  {am:12.3f} | {rows[-1][4]:>5d}/{n_people:<3d} false {res['false']:2d}"
            f"  {100 * res['mpjpe']:.1f} cm",
            flush=True,
        )
    r = np.array(rows, dtype=np.float64)
    print(
        f"mean         | {r[:, 0].mean():14.3f} {r[:, 1].mean():8.3f} | {r[:, 2].mean():11.3f}  "
        f"{r[:, 3].mean():12.3f} | found {int(r[:, 4].sum())}/{int(r[:, 5].sum())}  "
        f"MPJPE {100 * np.nanmean(r[:, 6]):.1f} cm"
    )


if __name__ == "__main__":
    main()

"""The views' 2D maps and the network's 3D heatmaps sampled at world points, for the refinement.

The refinement (decode/refine.py) scores tens of thousands of search points per frame (every
joint of every person, hundreds of points each), each against the maps of one joint or limb type.
Two things keep that cheap:

- `MapProjector` projects points into the views' padded maps by the visibility rule of
  geometry.py (as `model/unproject.map_grid` does), with the camera constants worked out once
  per rig (the inverse map affine computed once, zero distortion terms skipped): a few times
  fewer tensor operations per point than the general function.
- `Atlas` stacks the maps of all views and types in one image (one volume for the 3D
  heatmaps), with zero rows between them wider than the interpolation's reach, so each point is
  sampled on its own view's and type's map by shifting its row: one grid_sample per call for
  every row of every type in every view, and every point is sampled on one map only (not on all
  14 heatmaps or 26 PAF channels). Coordinates are first clamped to just outside the map, where
  its value is already 0, so no point reaches a neighbouring map.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..geometry import in_front, in_image, plumb_bob, r2_limit_torch
from ..layout import NUM_JOINTS
from ..model.unproject import PAD, CameraTensors
from ..model.voxels import VoxelGrid


class MapProjector:
    """World points -> pixel coordinates in the views' maps padded by PAD (map_grid's rule).

    cams: the views' CameraTensors (batch of 1). Where the map is a scaled (and
    shifted) image and K has no skew (every rig here), K and the map affine fold into one scale
    and offset per axis and the image bounds become map bounds: a few tensor operations fewer."""

    def __init__(self, cams: CameraTensors) -> None:
        dev = cams.K.device
        K, R, t, dist, A, size = (
            x[0].double().cpu().numpy()
            for x in (cams.K, cams.R, cams.t, cams.dist, cams.map_to_image, cams.image_size)
        )
        V = self.V = len(K)

        def col(x: np.ndarray) -> torch.Tensor:  # (V,) -> (V, 1)
            return torch.as_tensor(np.asarray(x).reshape(V, 1), dtype=torch.float32, device=dev)

        self.R = torch.as_tensor(R.reshape(-1, 3), dtype=torch.float32, device=dev)  # (3V, 3)
        self.t = torch.as_tensor(t.reshape(-1, 1), dtype=torch.float32, device=dev)  # (3V, 1)
        self.r2_limit = r2_limit_torch(cams.K[0].float(), cams.image_size[0].float())[:, None]
        self.k1, self.k2, self.p1, self.p2, self.k3 = (col(dist[:, i]) for i in range(5))
        self.radial = bool((dist[:, [0, 1, 4]] != 0).any())
        self.tangential = bool((dist[:, 2:4] != 0).any())
        Ainv = np.linalg.inv(A[:, :, :2])  # image -> map pixels
        m0 = PAD - (Ainv @ A[:, :, 2:])[..., 0]  # (V, 2)
        self.simple = bool(
            (K[:, 0, 1] == 0).all()
            and (Ainv[:, 0, 1] == 0).all()
            and (Ainv[:, 1, 0] == 0).all()
            and (np.diagonal(Ainv, 0, 1, 2) > 0).all()
        )
        if self.simple:  # map pixel = scale * distorted coordinate + offset
            self.scale = (col(Ainv[:, 0, 0] * K[:, 0, 0]), col(Ainv[:, 1, 1] * K[:, 1, 1]))
            self.offset = (
                col(Ainv[:, 0, 0] * K[:, 0, 2] + m0[:, 0]),
                col(Ainv[:, 1, 1] * K[:, 1, 2] + m0[:, 1]),
            )
            self.low = (col(-0.5 * Ainv[:, 0, 0] + m0[:, 0]), col(-0.5 * Ainv[:, 1, 1] + m0[:, 1]))
            self.high = (
                col((size[:, 0] - 0.5) * Ainv[:, 0, 0] + m0[:, 0]),
                col((size[:, 1] - 0.5) * Ainv[:, 1, 1] + m0[:, 1]),
            )
        self.K = torch.as_tensor(K, dtype=torch.float32, device=dev)
        self.Ainv = torch.as_tensor(Ainv, dtype=torch.float32, device=dev)
        self.m0 = torch.as_tensor(m0, dtype=torch.float32, device=dev)
        self.width, self.height = col(size[:, 0]), col(size[:, 1])

    def __call__(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """points (N, 3) -> padded map pixels x, y (V, N) each and seen (V, N) bool. An unseen
        point's pixels are arbitrary: multiply what is sampled there by `seen`."""
        V, N = self.V, points.shape[0]
        pc = torch.addmm(self.t, self.R, points.T.float()).reshape(V, 3, N)  # camera coordinates
        z = pc[:, 2]
        x, y = torch.div(pc[:, 0], z), torch.div(pc[:, 1], z)
        xd, yd, r2 = plumb_bob(
            x, y, self.k1, self.k2, self.p1, self.p2, self.k3, radial=self.radial, tangential=self.tangential
        )
        seen = in_front(z)
        seen &= r2 <= self.r2_limit
        if self.simple:
            mx = xd.mul_(self.scale[0]).add_(self.offset[0])
            my = yd.mul_(self.scale[1]).add_(self.offset[1])
            seen &= mx >= self.low[0]
            seen &= mx <= self.high[0]
            seen &= my >= self.low[1]
            seen &= my <= self.high[1]
            return mx, my, seen
        K, Ai, m0 = self.K, self.Ainv, self.m0
        u = torch.addcmul(K[:, 0, 2, None], xd, K[:, 0, 0, None]) + K[:, 0, 1, None] * yd
        v = torch.addcmul(K[:, 1, 2, None], yd, K[:, 1, 1, None])  # image pixels
        seen &= in_image(u, v, self.width, self.height)
        mx = torch.addcmul(m0[:, 0, None], u, Ai[:, 0, 0, None]) + Ai[:, 0, 1, None] * v
        my = torch.addcmul(m0[:, 1, None], v, Ai[:, 1, 1, None]) + Ai[:, 1, 0, None] * u
        return mx, my, seen


_WORKSPACE: dict[tuple, np.ndarray] = {}


def _zeroed(key: str, shape: tuple[int, ...], like: torch.Tensor) -> torch.Tensor:
    """A zero-initialized float32 buffer of `shape` on like's device. On the CPU it is kept per
    thread and handed out again to the next call with the same key and shape (fresh multi-MB
    buffers cost more in page faults than the sampling that reads them); callers overwrite the
    same region every time, so what they leave at zero stays zero. Kept as numpy memory and
    wrapped anew per call, so inference-mode and normal calls can share it."""
    if like.device.type != "cpu":
        return torch.zeros(shape, dtype=torch.float32, device=like.device)
    import threading

    key_t = (threading.get_ident(), key, tuple(shape))
    buf = _WORKSPACE.get(key_t)
    if buf is None:
        if len(_WORKSPACE) > 32:  # many shapes or threads: start again
            _WORKSPACE.clear()
        buf = _WORKSPACE[key_t] = np.zeros(shape, dtype=np.float32)
    return torch.from_numpy(buf)


_GAP = 5  # zero entries after each map of an atlas: more than bicubic's reach (2) + 2
_OUT = 3.0  # coordinates clamp to this far outside a map (where its value is 0 already)


class Atlas:
    """2D maps of T types (B, T, h, w), each padded by PAD replicated border pixels (the rule
    of `model/unproject.pad_maps`) and followed by `_GAP` zero rows, stacked as one
    (B, 1, T (h + 2 PAD + _GAP), w + 2 PAD) array for grid_sample (built in one allocation)."""

    def __init__(self, maps: torch.Tensor, key: str) -> None:
        B, T, h, w = maps.shape
        first, width = h + 2 * PAD, w + 2 * PAD
        out = _zeroed(key, (B, T, first + _GAP, width), maps)
        out[:, :, PAD : PAD + h, PAD : PAD + w] = maps
        out[:, :, :PAD, PAD : PAD + w] = maps[:, :, :1]  # replicate: rows
        out[:, :, PAD + h : first, PAD : PAD + w] = maps[:, :, -1:]
        out[:, :, :first, :PAD] = out[:, :, :first, PAD : PAD + 1]  # then columns
        out[:, :, :first, PAD + w :] = out[:, :, :first, PAD + w - 1 : PAD + w]
        self.image = out.reshape(B, 1, T * (first + _GAP), width)
        self.first, self.width, self.length = first, width, T * (first + _GAP)


class VolumeHeat:
    """The network's 3D joint heatmaps (>= 14, X, Y, Z) at world points (trilinear, 0 outside).

    Trilinear is the mix of the bilinear samples of the two Z slices around a point: every
    (joint, Z) slice (X, Y) is a tile of one 2D atlas (joints down, slices across, zero tiles
    for the slices just outside the grid, `_GAP` zeros between tiles), so a call is one bilinear
    grid_sample of two samples per point (CPU grid_sample is vectorized in 2D, not in 3D)."""

    def __init__(self, heat: torch.Tensor, grid: VoxelGrid) -> None:
        h = heat[:NUM_JOINTS].float()  # (J, X, Y, Z)
        J, X, Y, Z = h.shape
        tiles = _zeroed("volume", (J, X + _GAP, Z + 3, Y + _GAP), h)  # slices -1 .. Z + 1
        if h.device.type == "cpu":  # numpy copies a channels-last volume faster
            tiles.numpy()[:, :X, 1 : Z + 1, :Y] = h.numpy().transpose(0, 1, 3, 2)
        else:
            tiles[:, :X, 1 : Z + 1, :Y] = h.permute(0, 1, 3, 2)
        self.image = tiles.reshape(1, 1, J * (X + _GAP), (Z + 3) * (Y + _GAP))
        self.shape, self.Y = (X, Y, Z), Y
        self.origin = torch.as_tensor(grid.origin, dtype=torch.float32, device=heat.device)
        self.voxel = float(grid.voxel_size)

    def at(self, types: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """Heatmap of each row's joint type types[k] at its points (K, M, 3) -> (K, M)."""
        K, M, _ = points.shape
        X, Y, Z = self.shape
        H, W = self.image.shape[-2:]
        v = (points - self.origin).div_(self.voxel)  # voxel indices (finite)
        row = v[..., 0].clamp(-_OUT, X - 1 + _OUT).add_(((X + _GAP) * types).to(v.dtype)[:, None])
        z = v[..., 2].clamp(-1.0, float(Z))
        z0 = z.floor()
        col = v[..., 1].clamp(-_OUT, Y - 1 + _OUT).add_(z0, alpha=Y + _GAP).add_(Y + _GAP)
        g = torch.empty((1, 2, K * M, 2), dtype=torch.float32, device=points.device)
        torch.mul(row.reshape(-1), 2.0 / H, out=g[0, 0, :, 1]).add_(1.0 / H - 1.0)
        g[0, 1, :, 1] = g[0, 0, :, 1]  # align_corners=False
        torch.mul(col.reshape(-1), 2.0 / W, out=g[0, 0, :, 0]).add_(1.0 / W - 1.0)
        torch.add(g[0, 0, :, 0], 2.0 * (Y + _GAP) / W, out=g[0, 1, :, 0])  # slice z0 + 1
        out = F.grid_sample(
            self.image, g, mode="bilinear", padding_mode="zeros", align_corners=False
        ).reshape(2, K, M)
        return torch.lerp(out[0], out[1], z.sub_(z0))


def _grid2d(
    atlas: Atlas, width: int, mx: torch.Tensor, my: torch.Tensor, types: torch.Tensor
) -> torch.Tensor:
    """grid_sample coordinates (B, 1, N, 2) on a (B, 1, ., width) atlas of padded map pixels
    mx, my (B, N) (contiguous; overwritten) of K rows (row k on the map of type types[k] of
    each batch item)."""
    B, N = mx.shape
    grid = torch.empty((B, 1, N, 2), dtype=torch.float32, device=mx.device)
    x = _clamp_out_(mx, width)
    torch.mul(x, 2.0 / width, out=grid[:, 0, :, 0]).add_(1.0 / width - 1.0)
    y = _clamp_out_(my, atlas.first).reshape(B, len(types), -1)
    y.add_(((atlas.first + _GAP) * types).to(y.dtype)[:, None])  # onto its type's map
    torch.mul(y.reshape(B, N), 2.0 / atlas.length, out=grid[:, 0, :, 1]).add_(1.0 / atlas.length - 1.0)
    return grid


def _clamp_out_(x: torch.Tensor, size: int) -> torch.Tensor:
    """Map coordinates (pixel units, in place) clamped to [-_OUT, size - 1 + _OUT], NaN and inf
    too. Exact: beyond the clamp every interpolation weight falls on zeros."""
    return torch.nan_to_num_(x, nan=-_OUT, posinf=size + _OUT, neginf=-_OUT).clamp_(-_OUT, size - 1 + _OUT)


class ViewHeat:
    """The views' 2D joint heatmaps at world points (bicubic; the projection rule of map_grid)."""

    def __init__(self, heat: torch.Tensor, project: MapProjector) -> None:
        self.project, self.V = project, heat.shape[1]
        self.atlas = Atlas(heat[0].float(), "heat")  # (V, 1, ., w')
        self.width = self.atlas.width

    def per_view(self, types: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Heatmap of each row's joint type types[k] at its points (K, M, 3) per view ->
        values (V, K, M), 0 where unseen, and the seen mask (V, K, M)."""
        K, M, _ = points.shape
        V = self.V
        mx, my, seen = self.project(points.reshape(-1, 3))  # (V, K M) each
        grid = _grid2d(self.atlas, self.width, mx, my, types)
        out = F.grid_sample(
            self.atlas.image, grid, mode="bicubic", padding_mode="zeros", align_corners=False
        )  # (V, 1, 1, K M)
        seen = seen.reshape(V, K, M)
        return out.reshape(V, K, M).mul_(seen), seen


class ViewPafs:
    """The views' 2D part-affinity fields along world segments (bilinear, map_grid's rule)."""

    def __init__(self, paf: torch.Tensor, project: MapProjector) -> None:
        V, L, _, h, w = paf.shape[1:]
        self.project, self.V, self.L = project, V, L
        self.atlas = Atlas(paf[0].float().reshape(V, 2 * L, h, w), "paf")  # (V, 1, ., w')
        self.width = self.atlas.width

    def limb(self, types: torch.Tensor, a: torch.Tensor, b: torch.Tensor, samples: int) -> torch.Tensor:
        """Each row's limb type types[k] from a[k] to b[k] (K, T, 3) -> (K, T): the mean over
        the views that see both ends of the mean PAF . unit(proj b - proj a) at `samples`
        points along the segment (OpenPose's limb score)."""
        K, T, _ = a.shape
        n, S, V = K * T, samples, self.V
        s = torch.linspace(0.0, 1.0, S, device=a.device)
        q = a[:, :, None] + s[None, None, :, None] * (b - a)[:, :, None]  # (K, T, S, 3)
        pts = torch.cat([a.reshape(-1, 3), b.reshape(-1, 3), q.reshape(-1, 3)])
        mx, my, seen = self.project(pts)  # (V, 2n + n S) each
        d = torch.stack([mx[:, n : 2 * n] - mx[:, :n], my[:, n : 2 * n] - my[:, :n]], -1)
        u = torch.nan_to_num(d / d.norm(dim=-1, keepdim=True).clamp_min(1e-6))
        u = u.reshape(V, K, T, 1, 2)
        qx = mx[:, 2 * n :].repeat(1, 2)  # (V, 2 n S): x, y
        qy = my[:, 2 * n :].repeat(1, 2)
        maps = torch.cat([2 * types, 2 * types + 1])  # channel x, y
        grid = _grid2d(self.atlas, self.width, qx, qy, maps)
        out = F.grid_sample(
            self.atlas.image, grid, mode="bilinear", padding_mode="zeros", align_corners=False
        ).reshape(V, 2, K, T, S)
        out = out * seen[:, 2 * n :].reshape(V, 1, K, T, S)
        dot = (out[:, 0] * u[..., 0] + out[:, 1] * u[..., 1]).mean(-1)  # (V, K, T)
        both = (seen[:, :n] & seen[:, n : 2 * n]).float().reshape(V, K, T)
        return (dot * both).sum(0) / both.sum(0).clamp_min(1)

"""Volumetric core speed: unprojection, V2V, sub-voxel peaks, 3D PAF decoder; one table.

    .venv/bin/python -m bench.bench_volumetric [--device cpu|cuda] [--threads 2] [--reps 3]
        [--no-paper-fp32]

Rows: unprojection (4 views, 53 channels, CPU and paper grids); VolumetricNet V2V32 / V2V64 on
the CPU grid (32x32x16 @ 15 cm) and the paper grid (64x64x32 @ 7.5 cm), fp32 and bf16 autocast +
channels_last_3d (batch 1, inference); peaks and the whole decoder on GT-target volumes of 1, 5,
10, 20 people (CPU grid); unprojection for 1..10 views. Times are medians in ms; the variants of a
row group take turns in every repetition, so load from other processes hits them alike; the
table shows the best and the median of the repetitions (on a shared machine the best is the
steadier number).
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import TypeVar

import numpy as np
import torch
from numpy.typing import ArrayLike

from light3dpose_ros.config import DecodeConfig
from light3dpose_ros.decode.peaks import find_peaks
from light3dpose_ros.decode.skeletons import decode
from light3dpose_ros.geometry import look_at
from light3dpose_ros.layout import STANDING_TEMPLATE as TEMPLATE
from light3dpose_ros.model.targets import make_targets
from light3dpose_ros.model.unproject import unproject
from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet
from light3dpose_ros.model.voxels import CPU_GRID, PAPER_GRID

Key = TypeVar("Key", bound=Hashable)


def timed(
    fns: dict[Key, Callable[[], object]], reps: int, sync: Callable[[], None]
) -> dict[Key, tuple[float, float]]:
    """(best, median) ms per fn over reps after one warm-up; fns take turns in every rep."""
    times: dict[Key, list[float]] = {k: [] for k in fns}
    for rep in range(reps + 1):
        for k, fn in fns.items():
            sync()
            t0 = time.perf_counter()
            fn()
            sync()
            if rep:
                times[k].append((time.perf_counter() - t0) * 1e3)
    return {k: (min(v), statistics.median(v)) for k, v in times.items()}


def crowd(n: int, rng: np.random.Generator, half: float = 2.0) -> np.ndarray:
    kx = int(np.ceil(np.sqrt(n)))
    ky = int(np.ceil(n / kx))
    cell = 2 * half / np.array([kx, ky])
    out = []
    for c in rng.permutation(kx * ky)[:n]:
        xy = (np.array([c % kx, c // kx]) + 0.5) * cell - half
        yaw = rng.uniform(0, 2 * np.pi)
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        out.append((TEMPLATE + rng.normal(0, 0.03, TEMPLATE.shape)) @ Rz.T + [*xy, 0.0])
    return np.stack(out)


def cameras(n: int, device: torch.device, h: int = 46, w: int = 82) -> dict[str, torch.Tensor]:
    Rs, ts = zip(
        *(
            look_at([4.5 * np.cos(a), 4.5 * np.sin(a), 2.5], [0, 0, 1.0])
            for a in np.linspace(0, 2 * np.pi, n, endpoint=False)
        )
    )
    K = np.array([[450.0, 0, 328], [0, 450.0, 184], [0, 0, 1]])

    def t(x: ArrayLike) -> torch.Tensor:
        return torch.tensor(np.asarray(x), dtype=torch.float32, device=device)[None]

    return {
        "K": t([K] * n),
        "dist": t(np.zeros((n, 5))),
        "R": t(np.stack(Rs)),
        "t": t(np.stack(ts)),
        "map_to_image": t([[[8, 0, 3.5], [0, 8, 3.5]]] * n),
        "image_size": t([[656, 368]] * n),
        "maps": torch.rand(1, n, 53, h, w, device=device),
    }


def run_unproject(cam: dict[str, torch.Tensor], pts: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return unproject(
            cam["maps"],
            cam["K"],
            cam["dist"],
            cam["R"],
            cam["t"],
            cam["map_to_image"],
            cam["image_size"],
            None,
            pts,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument(
        "--no-paper-fp32",
        action="store_true",
        help="skip V2V64 fp32 on the paper grid (seconds per run on 2 cores)",
    )
    args = ap.parse_args()
    from bench.machine import machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    sync = (lambda: torch.cuda.synchronize(dev)) if dev.type == "cuda" else (lambda: None)
    rows: list[tuple[str, str, tuple[float, float]]] = []
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    print(
        f"device {dev} ({torch.cuda.get_device_name(dev) if dev.type == 'cuda' else 'CPU'}), "
        f"torch {torch.__version__}, threads {args.threads}, amx_bf16 "
        f"{'amx_bf16' in flags}, reps {args.reps}"
    )

    cam4 = cameras(4, dev)
    for name, grid in (("CPU grid", CPU_GRID), ("paper grid", PAPER_GRID)):
        pts = grid.centers(device=dev)[None]
        ms = timed({"x": functools.partial(run_unproject, cam4, pts)}, args.reps, sync)["x"]
        rows.append(("unproject 4 views x 53 ch", name, ms))

    for width in (32, 64):
        net = VolumetricNet(VolumetricConfig(v2v_width=width)).to(dev).eval()
        net_cl = VolumetricNet(VolumetricConfig(v2v_width=width)).to(dev).eval()
        # (torch's stubs for Module.to lack its documented memory_format keyword)
        net_cl = net_cl.to(memory_format=torch.channels_last_3d)  # type: ignore[call-overload]
        for gname, grid in (("CPU grid", CPU_GRID), ("paper grid", PAPER_GRID)):
            x = torch.rand(1, 53, *grid.shape, device=dev)
            x_cl = x.contiguous(memory_format=torch.channels_last_3d)

            def fp32(n: VolumetricNet = net, x: torch.Tensor = x) -> None:
                with torch.no_grad():
                    n(x)

            def bf16(n: VolumetricNet = net_cl, x: torch.Tensor = x_cl) -> None:
                with torch.no_grad(), torch.autocast(dev.type, dtype=torch.bfloat16):
                    n(x)

            fns: dict[str, Callable[[], object]] = {"bf16": bf16}
            slow = width == 64 and grid is PAPER_GRID and dev.type == "cpu"
            if not (slow and args.no_paper_fp32):
                fns["fp32"] = fp32
            res = timed(fns, 1 if slow else args.reps, sync)
            for k in ("fp32", "bf16"):
                if k in res:
                    label = "fp32" if k == "fp32" else "bf16 autocast + channels_last_3d"
                    rows.append((f"V2V{width} {label}", gname, res[k]))

    cfg = DecodeConfig()
    vols = {}
    for n in (1, 5, 10, 20):
        gt = crowd(n, np.random.default_rng(n))
        heat, paf = make_targets(torch.tensor(gt[None], dtype=torch.float32), CPU_GRID, 0.15, 0.15)
        vols[n] = torch.cat([heat, paf], 1)[0].to(dev)
    peak = timed(
        {n: functools.partial(find_peaks, v[:14], CPU_GRID, cfg) for n, v in vols.items()}, args.reps, sync
    )
    dec = timed({n: functools.partial(decode, v, CPU_GRID, cfg) for n, v in vols.items()}, args.reps, sync)
    found = {n: len(decode(v, CPU_GRID, cfg)) for n, v in vols.items()}
    for n in vols:
        rows.append((f"peaks, {n} people", "CPU grid", peak[n]))
    for n in vols:
        rows.append((f"decoder (peaks + PAF assembly), {n} people [found {found[n]}]", "CPU grid", dec[n]))

    pts = CPU_GRID.centers(device=dev)[None]
    cams = {v: cameras(v, dev) for v in range(1, 11)}
    uv = timed({v: functools.partial(run_unproject, c, pts) for v, c in cams.items()}, args.reps, sync)
    for v in cams:
        rows.append((f"unproject {v} views x 53 ch", "CPU grid", uv[v]))

    wide = max(len(r[0]) for r in rows)
    print(f"{'what':<{wide}}  {'grid':<10}  {'best ms':>9}  {'median ms':>9}")
    for what, grid_name, (best, med) in rows:
        print(f"{what:<{wide}}  {grid_name:<10}  {best:9.1f}  {med:9.1f}")


if __name__ == "__main__":
    main()

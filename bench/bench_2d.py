"""2D stage speed: torch (fp32 and bf16, channels_last) vs cv2.dnn on the same inputs, same run.

    .venv/bin/python -m bench.bench_2d [--threads N] [--reps R] [--views V] [--stats]

Prints ms per view at 656x368 for batch 1 and all views batched, the torch/cv2 ratio, what bf16
does to peaks (positions, heights) and PAFs, and on CUDA (when present) batched views.
`--stats` prints the map statistics of docs/2d-maps.md (peak heights, widths, PAF magnitudes).

On a CPU shared with other busy processes, torch's OpenMP threads spin-wait by default and lose
badly with 2+ threads; `OMP_WAIT_POLICY=PASSIVE` (set before Python starts) avoids that
(docs/performance.md, "Timing on a loaded CPU").
"""

from __future__ import annotations

import argparse
import functools
import itertools
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import torch

from bench.images import read_image
from light3dpose_ros.config import Views2DConfig
from light3dpose_ros.decode.greedy2d import find_peaks, limb_score
from light3dpose_ros.layout import CMU14_JOINTS, CMU14_LIMBS
from light3dpose_ros.model import tfpose_weights as tw
from light3dpose_ros.runtime.cpu import has_amx
from light3dpose_ros.views2d import Views2D

DEMO = Path(__file__).resolve().parents[2] / "shared" / "data" / "panoptic_demo"


def timed(
    fns: dict[str, Callable[[], object]], reps: int, sync: Callable[[], None] = lambda: None
) -> dict[str, float]:
    """Median wall time in ms of each fn over reps, after a warm-up; the fns take turns in every
    rep so that load from other processes hits them alike."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for rep in range(reps + 1):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            sync()
            if rep:
                times[name].append((time.perf_counter() - t0) * 1e3)
    return {name: statistics.median(t) for name, t in times.items()}


def demo_images(frame: str = "00004500", limit: int = 5) -> tuple[list[str], list[np.ndarray]]:
    names = sorted(p.name for p in DEMO.iterdir() if p.is_dir())[:limit]
    return names, [read_image(DEMO / n / f"{n}_{frame}.jpg") for n in names]


def subpixel(h: np.ndarray, u: int, v: int) -> np.ndarray:
    """Peak position refined by a 3-point parabola in x and y."""
    out = np.array([u, v], float)
    for axis, (du, dv) in enumerate(((1, 0), (0, 1))):
        if u - du > 0 and u + du < h.shape[1] and v - dv > 0 and v + dv < h.shape[0]:
            lo, c, hi = h[v - dv, u - du], h[v, u], h[v + dv, u + du]
            d = lo - 2 * c + hi
            if d < 0:
                out[axis] += 0.5 * (lo - hi) / d
    return out


def compare_bf16(ref: list, test: list, threshold: float = 0.3) -> None:
    """Peaks of fp32 vs bf16 maps: matched counts, position shifts, height and PAF differences."""
    shifts, dh, missed, extra = [], [], 0, 0
    for (h1, _p1, _), (h2, _p2, _) in zip(ref, test):
        for j in range(h1.shape[0]):
            a, b = find_peaks(h1[j], threshold), find_peaks(h2[j], threshold)
            used = set()
            for u, v, s in a:
                d = [np.hypot(u - x, v - y) for x, y, _ in b]
                k = int(np.argmin(d)) if d else -1
                if k < 0 or d[k] > 2 or k in used:
                    missed += 1
                    continue
                used.add(k)
                shifts.append(
                    np.linalg.norm(
                        subpixel(h1[j], int(u), int(v)) - subpixel(h2[j], int(b[k][0]), int(b[k][1]))
                    )
                )
                dh.append(abs(s - b[k][2]))
            extra += len(b) - len(used)
    heat = max(np.abs(r[0] - t[0]).max() for r, t in zip(ref, test))
    paf = max(np.abs(r[1] - t[1]).max() for r, t in zip(ref, test))
    print(
        f"bf16 vs fp32 peaks (> {threshold}): {len(shifts)} matched, {missed} lost, {extra} new; "
        f"sub-pixel shift median {np.median(shifts):.3f} max {np.max(shifts):.3f} map px; "
        f"height |diff| median {np.median(dh):.4f} max {np.max(dh):.4f}; "
        f"max |diff| heatmaps {heat:.3f}, PAFs {paf:.3f}"
    )


def bench_cpu(views: Views2D, fast: Views2D, images: list[np.ndarray], reps: int) -> None:
    net = cv2.dnn.readNetFromTensorflow(str(tw.cache_dir() / tw.PB_NAME))
    batch_np = np.stack([views.preprocess(im)[0] for im in images])
    batch = torch.from_numpy(batch_np)
    n = len(images)

    def cv2_run(x: np.ndarray) -> Callable[[], object]:
        def f() -> object:
            net.setInput(x)
            return net.forward()

        return f

    one = timed(
        {
            "cv2.dnn": cv2_run(batch_np[:1]),
            "torch fp32+CL": lambda: views.forward_raw(batch[:1]),
            "torch bf16+CL": lambda: fast.forward_raw(batch[:1]),
        },
        reps,
    )
    many = timed(
        {
            "cv2.dnn": cv2_run(batch_np),
            "torch fp32+CL": lambda: views.forward_raw(batch),
            "torch bf16+CL": lambda: fast.forward_raw(batch),
        },
        reps,
    )
    rows = {name: (one[name], many[name] / n) for name in one}
    base1, basen = rows["cv2.dnn"]
    print(
        f"{'CPU 656x368':<16}{'ms/view b=1':>12}{f'ms/view b={n}':>13}{'ratio b=1':>11}{f'ratio b={n}':>11}"
    )
    for name, (t1, tn) in rows.items():
        print(f"{name:<16}{t1:>12.1f}{tn:>13.1f}{t1 / base1:>11.2f}{tn / basen:>11.2f}")
    print("(ratio = time / cv2.dnn time; < 1 means faster than cv2.dnn)")
    full = views(images)
    ref = net_outputs_close(net, batch_np, views)
    print(f"torch fp32 vs cv2.dnn on these {n} views: max |diff| {ref:.2e}")
    t0 = time.perf_counter()
    views(images)
    print(
        f"Views2D.__call__ (preprocess + forward + CMU14) fp32: {(time.perf_counter() - t0) * 1e3 / n:.1f} ms/view"
    )
    compare_bf16(full, fast(images))


def net_outputs_close(net: cv2.dnn.Net, batch_np: np.ndarray, views: Views2D) -> float:
    net.setInput(batch_np)
    return float(np.abs(net.forward() - views.forward_raw(torch.from_numpy(batch_np)).numpy()).max())


def bench_cuda(cfg: Views2DConfig, images: list[np.ndarray], reps: int) -> None:
    sync = torch.cuda.synchronize
    name = torch.cuda.get_device_name()
    for precision in ("fp32", "bf16"):
        v = Views2D(cfg, "cuda", precision)
        for n in (1, len(images), 4 * len(images)):
            batch = torch.from_numpy(
                np.stack([v.preprocess(im)[0] for im in itertools.islice(itertools.cycle(images), n)])
            ).cuda()
            ms = timed({"run": functools.partial(v.forward_raw, batch)}, reps, sync)["run"]
            print(f"CUDA {name} {precision} batch {n:>2}: {ms / n:7.2f} ms/view ({ms:.1f} ms/batch)")


def map_stats(views: Views2D) -> None:
    """Peak heights, Gaussian widths and PAF magnitudes over all demo images (docs/2d-maps.md)."""
    heights: dict[int, list[float]] = {j: [] for j in range(14)}
    sigmas: list[float] = []
    axis_mag, line_mag = [], []
    for frame in sorted({p.stem.split("_")[-1] for p in DEMO.glob("*/*.jpg")}):
        for heat, paf, _ in views(demo_images(frame)[1]):
            for j in range(14):
                for u, v, s in find_peaks(heat[j]):
                    heights[j].append(s)
                    u, v = int(u), int(v)
                    for du, dv in ((1, 0), (0, 1)):
                        if u - du > 0 and u + du < heat.shape[2] and v - dv > 0 and v + dv < heat.shape[1]:
                            logs = np.log(
                                np.maximum([heat[j, v - dv, u - du], s, heat[j, v + dv, u + du]], 1e-6)
                            )
                            curv = 2 * logs[1] - logs[0] - logs[2]
                            if curv > 1e-3:
                                sigmas.append(float(np.sqrt(1 / curv)))
            for k, (ja, jb) in enumerate(CMU14_LIMBS):
                pa, pb = find_peaks(heat[ja]), find_peaks(heat[jb])
                for a, b in itertools.product(pa, pb):
                    if limb_score(paf[k], a[:2], b[:2]) > 0.5:  # a real limb
                        mid = np.rint((a[:2] + b[:2]) / 2).astype(int)
                        axis_mag.append(float(np.linalg.norm(paf[k][:, mid[1], mid[0]])))
                        pts = np.linspace(a[:2], b[:2], 10).round().astype(int)
                        line_mag.append(float(np.linalg.norm(paf[k][:, pts[:, 1], pts[:, 0]], axis=0).mean()))
    allh = np.concatenate([heights[j] for j in range(14)])
    print(
        f"peak heights (> 0.3): n={len(allh)} median {np.median(allh):.3f} p10 "
        f"{np.percentile(allh, 10):.3f} p90 {np.percentile(allh, 90):.3f} max {allh.max():.3f}"
    )
    print(
        "  per joint median: "
        + ", ".join(f"{CMU14_JOINTS[j]} {np.median(heights[j]):.2f}" for j in range(14) if heights[j])
    )
    print(
        f"Gaussian sigma (map px): median {np.median(sigmas):.2f} p10 {np.percentile(sigmas, 10):.2f} "
        f"p90 {np.percentile(sigmas, 90):.2f}"
    )
    print(
        f"PAF |v| at limb midpoints: median {np.median(axis_mag):.3f}; mean along limbs: "
        f"median {np.median(line_mag):.3f} (n={len(line_mag)})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--stats", action="store_true", help="also print the map statistics")
    parser.add_argument("--device", default="cpu", help="unused: CPU always, CUDA too where present")
    args = parser.parse_args()
    from bench.machine import machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)
    tw.ensure_weights()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    cfg = Views2DConfig(input_width=656, input_height=368)
    names, images = demo_images(limit=args.views)
    print(
        f"torch {torch.__version__}, OpenCV {cv2.__version__}, {args.threads} thread(s), "
        f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(default)')}, "
        f"AMX bf16: {has_amx()}, load {os.getloadavg()[0]:.1f}, views: {' '.join(names)}"
    )
    views, fast = Views2D(cfg, "cpu", "fp32"), Views2D(cfg, "cpu", "bf16")
    bench_cpu(views, fast, images, args.reps)
    if torch.cuda.is_available():
        bench_cuda(cfg, images, max(args.reps, 10))
    if args.stats:
        map_stats(views)


if __name__ == "__main__":
    main()

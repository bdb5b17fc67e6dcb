"""The two networks per backend: time, CPU time, MACs and the share of the CPU's bf16 peak.

    .venv/bin/python -m bench.bench_backends [--views 4] [--reps 7] [--threads 2]

Rows: the 2D network (mobilenet_thin at the default 656x368, --views views in one call) and
the shipped V2V32 (32x32x16 grid), each in torch fp32 / bf16 (the Estimator's torch path:
channels_last, autocast), OpenVINO f32 / bf16 and onnxruntime fp32, as the Estimator builds
them. The variants take turns in every repetition, so load from other processes hits them
alike; the table shows the best and the median wall time and the median CPU time of this
process (all threads: on a shared machine the steadier number). MACs are counted with forward
hooks on every convolution (docs/performance.md); "% peak" = MACs / best time over the assumed
bf16 peak (--peak-tmacs, default: 2 cores x 512 bf16 MACs per cycle with AMX x 2.6 GHz).
Runs in a worker thread, as the node's inference does (see bench_node.py).
"""

from __future__ import annotations

import argparse
import functools
import os
import resource
import statistics
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from light3dpose_ros.config import EstimatorConfig
from light3dpose_ros.estimator import Estimator

VARIANTS = (
    ("torch", "fp32"),
    ("torch", "bf16"),
    ("openvino", "fp32"),
    ("openvino", "bf16"),
    ("onnxruntime", "fp32"),
)


def count_macs(model: nn.Module, x: torch.Tensor) -> int:
    """Multiply-accumulates of every Conv / ConvTranspose in one forward pass on `x`."""
    total = [0]
    kinds = (nn.Conv2d, nn.Conv3d, nn.ConvTranspose2d, nn.ConvTranspose3d)

    def hook(m: nn.Module, inputs: tuple[torch.Tensor, ...], out: torch.Tensor) -> None:
        assert isinstance(m, kinds)  # registered on these only
        w = m.weight
        if isinstance(m, (nn.ConvTranspose2d, nn.ConvTranspose3d)):
            total[0] += inputs[0].numel() * w.shape[1] * w[0, 0].numel()  # per input element
        else:
            total[0] += out.numel() * w[0].numel()  # per output: cin/groups * k

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, kinds)]
    with torch.inference_mode():
        model(x)
    for h in handles:
        h.remove()
    return total[0]


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def build(args: argparse.Namespace) -> dict[str, tuple[Callable[[], Any], Callable[[], Any]]]:
    """name -> (2D call, V2V call) for each variant."""
    rng = np.random.default_rng(0)
    batch = torch.from_numpy(rng.uniform(0, 255, (args.views, 3, 368, 656)).astype(np.float32))
    out: dict[str, tuple[Callable[[], Any], Callable[[], Any]]] = {}
    for backend, precision in VARIANTS:
        est = Estimator(EstimatorConfig(backend=backend, precision=precision, threads=args.threads), {})
        views = est.views2d
        volume = torch.rand(1, est.net_cfg.in_channels, *est.grid.shape)
        out[f"{backend} {precision}"] = (
            functools.partial(views.forward_raw, batch),
            functools.partial(est._run_net, volume),
        )
        args.models = (views.model, est.net, batch, volume)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=4)
    parser.add_argument("--reps", type=int, default=7)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--peak-tmacs",
        type=float,
        default=2 * 512 * 2.6e9 / 1e12,
        help="assumed bf16 peak in 10^12 MAC/s (default: 2 cores, AMX, 2.6 GHz)",
    )
    parser.add_argument("--device", default="cpu", help="unused: CPU backends only")
    args = parser.parse_args()
    from bench.machine import machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)
    torch.set_num_threads(args.threads)
    fns = build(args)
    model2d, v2v, batch, volume = args.models
    macs = {"2D": count_macs(model2d, batch), "V2V": count_macs(v2v, volume)}
    rows: dict[tuple[str, str], list[tuple[float, float]]] = {}

    def measure() -> None:
        for f2d, fv in fns.values():  # warm-up (first-shape compilation)
            f2d(), fv()
        for _ in range(args.reps):
            for name, calls in fns.items():
                for net, fn in zip(("2D", "V2V"), calls):
                    c, t = cpu_seconds(), time.perf_counter()
                    fn()
                    rows.setdefault((net, name), []).append(
                        (1e3 * (time.perf_counter() - t), 1e3 * (cpu_seconds() - c))
                    )

    worker = threading.Thread(target=measure)
    worker.start()
    worker.join()
    print(
        f"{os.cpu_count()} CPUs, {args.threads} threads, {args.views} views (2D at 656x368), "
        f"V2V32 on 32x32x16; assumed bf16 peak {args.peak_tmacs:.2f} TMAC/s; "
        f"2D {macs['2D'] / args.views / 1e9:.2f} GMAC per view, V2V "
        f"{macs['V2V'] / 1e9:.2f} GMAC"
    )
    print(
        f"{'network':>7} {'backend':>16} | {'best ms':>8} {'median ms':>9} {'CPU ms':>7} | "
        f"{'GMAC/s':>7} {'% peak':>6}"
    )
    for (net, name), times in rows.items():
        wall = [w for w, _ in times]
        best = min(wall)
        rate = macs[net] / (best / 1e3) / 1e9
        print(
            f"{net:>7} {name:>16} | {best:>8.1f} {statistics.median(wall):>9.1f} "
            f"{statistics.median(c for _, c in times):>7.1f} | {rate:>7.0f} "
            f"{100 * rate / (args.peak_tmacs * 1e3):>6.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

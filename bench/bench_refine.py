"""Cost of the joint refinement on the 2D heatmaps (decode/refine.py) inside `Estimator.fuse`.

    .venv/bin/python bench/bench_refine.py [--device cpu|cuda] [--threads 1] [--reps 5]

The shipped model's volumetric half on rendered noisy maps (synth/) of 1, 3 and 10 people seen by
4 and 10 random cameras, five ways taking turns in every repetition: the decoder alone
(refine off), refinement without and with the volume prior, + completion on the 2D heatmaps,
and the default (+ completion from the volume). Prints
the best and median ms and the ratio of each to the decoder alone, measured side by side.
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from light3dpose_ros.eval import fuse_sample, make_estimator  # noqa: E402
from light3dpose_ros.synth.poses import sample_scene  # noqa: E402
from light3dpose_ros.synth.render import NoiseConfig  # noqa: E402
from light3dpose_ros.synth.rigs import random_rig  # noqa: E402
from light3dpose_ros.synth.scenes import render_sample  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--reps", type=int, default=5)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    est = make_estimator("", args.device, "auto")
    base = est.cfg.decode
    variants = {"decoder only": dataclasses.replace(base, refine=False),
                "+ refine": dataclasses.replace(base, complete=False, refine_prior=0.0),
                "+ refine (volume prior)": dataclasses.replace(base, complete=False),
                "+ refine + complete (2D)": dataclasses.replace(base, complete_volume=False),
                "default (+ volume)": base}
    print(f"{est.describe()}\ntorch threads {args.threads}, {args.reps} repetitions\n")
    print("| people | views | variant | best ms | median ms | x decoder only (median) |")
    print("|---:|---:|---|---:|---:|---:|")
    rng = np.random.default_rng(0)
    for people in (1, 3, 10):
        for views in (4, 10):
            gt = sample_scene(rng, people, (0.0, 0.0), (1.8, 1.8))
            sample = render_sample(rng, gt, random_rig(rng, views), NoiseConfig())
            times: dict[str, list[float]] = {k: [] for k in variants}
            for rep in range(args.reps + 1):
                for name, cfg in variants.items():
                    est.cfg.decode = cfg
                    if args.device.startswith("cuda"):
                        torch.cuda.synchronize()
                    t0 = time.perf_counter()
                    fuse_sample(est, sample, range(views))
                    if args.device.startswith("cuda"):
                        torch.cuda.synchronize()
                    if rep:
                        times[name].append(1e3 * (time.perf_counter() - t0))
            ref = statistics.median(times["decoder only"])
            for name, t in times.items():
                med = statistics.median(t)
                print(f"| {people} | {views} | {name} | {min(t):.0f} | {med:.0f} | "
                      f"{med / ref:.2f} |", flush=True)
    est.cfg.decode = base
    return 0


if __name__ == "__main__":
    sys.exit(main())

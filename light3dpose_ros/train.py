"""`light3dpose train`: train the volumetric network on synthetic scenes over random rigs.

Every sample is drawn and rendered on the fly (synth/): people, a random or real Panoptic rig of
1-10 cameras, detector-like 2D maps; features -> unprojection into a random cube crop of the
space (the paper's random cube embedding, plus 90-degree rotations about z) -> V2V -> SmoothL1
against 3D Gaussian / PAF targets. Adam, lr 0.002 with step decay x0.3 at every quarter of the
run (the paper: every 50 of 200 epochs). Data generation runs in a worker process beside the
optimizer. Checkpoints (weights + config, `model.volumetric.save_checkpoint`) are written every
few minutes to OUT/last.pt with the optimizer state in OUT/state.pt; `--resume` continues.

The network is fully convolutional: it trains on crops (default 16^3 voxels = 2.4 m, 4x cheaper
than the whole 32x32x16 CPU grid) and runs on the whole grid, which the checkpoint's config names.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .config import PRECISIONS, GridConfig
from .outfiles import atomic_output
from .views2d import resolve_precision

DEFAULT_OUT = "runs/train"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=DEFAULT_OUT, help="run folder (checkpoints, log)")
    p.add_argument("--steps", type=int, default=1500, help="optimizer steps in the whole run")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--decay", type=float, default=0.3, help="step-decay factor")
    p.add_argument(
        "--decay-every",
        type=int,
        default=0,
        help="steps between decays (0 = a quarter of --steps, as the paper's 50/200)",
    )
    p.add_argument(
        "--grid",
        type=int,
        nargs=3,
        default=[32, 32, 16],
        metavar=("QX", "QY", "QZ"),
        help="the inference grid the checkpoint is for",
    )
    p.add_argument("--voxel-size", type=float, default=0.15)
    p.add_argument(
        "--crop",
        type=int,
        nargs=3,
        default=[16, 16, 16],
        metavar=("CX", "CY", "CZ"),
        help="training crop (random cube embedding), voxels",
    )
    p.add_argument("--v2v-width", type=int, default=32)
    p.add_argument(
        "--v2v-front-kernel",
        type=int,
        default=0,
        choices=(0, 3, 5, 7),
        help="the V2V's front convolution (0 = 7, or --init's); with --init a new size starts "
        "from its weights, the front cropped or padded (model.volumetric.with_front_kernel)",
    )
    p.add_argument("--feature-mode", default="paf3d")
    p.add_argument("--sigma", type=float, default=0.15, help="3D Gaussian sd of targets (m)")
    p.add_argument("--paf-radius", type=float, default=0.15, help="3D PAF target radius (m)")
    p.add_argument("--loss", default="smoothl1", choices=("smoothl1", "l1", "l2"))
    p.add_argument("--heat-weight-ratio", type=float, default=1.0)
    p.add_argument("--views", type=int, nargs=2, default=[1, 10], metavar=("MIN", "MAX"))
    p.add_argument("--people", type=int, nargs=2, default=[1, 10], metavar=("MIN", "MAX"))
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="auto", choices=PRECISIONS)
    p.add_argument("--checkpoint-minutes", type=float, default=3.0)
    p.add_argument("--workers", type=int, default=1, help="data worker processes (0 = inline)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt + state.pt")
    p.add_argument("--init", default="", help="start from these weights (a checkpoint)")
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar (log lines only)")


class SyntheticBatches(torch.utils.data.IterableDataset):
    """Endless (input volume, targets) batches, seeded by (seed, step) so a resume goes on with
    fresh, reproducible data."""

    def __init__(
        self,
        scene_cfg: Any,
        crop: GridConfig,
        feature_mode: str,
        batch_size: int,
        sigma: float,
        paf_radius: float,
        seed: int,
        start_step: int,
    ) -> None:
        super().__init__()
        self.scene_cfg, self.crop, self.feature_mode = scene_cfg, crop, feature_mode
        self.batch_size, self.sigma, self.paf_radius = batch_size, sigma, paf_radius
        self.seed, self.start_step = seed, start_step

    def __iter__(self) -> Iterator[tuple[torch.Tensor, torch.Tensor, dict]]:
        info = torch.utils.data.get_worker_info()
        worker, workers = (info.id, info.num_workers) if info else (0, 1)
        if info is not None:
            torch.set_num_threads(1)
        step = self.start_step + worker
        while True:
            rng = np.random.default_rng([self.seed, step])
            yield make_batch(
                rng,
                self.scene_cfg,
                self.crop,
                self.feature_mode,
                self.batch_size,
                self.sigma,
                self.paf_radius,
            )
            step += workers


def make_batch(
    rng: np.random.Generator,
    scene_cfg: Any,
    crop: GridConfig,
    feature_mode: str,
    batch_size: int,
    sigma: float,
    paf_radius: float,
) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """One batch: unprojected features (B, C, *crop), targets (B, 14 + 39, *crop), stats."""
    from .model.features import view_features
    from .model.targets import make_targets
    from .model.unproject import unproject
    from .model.voxels import VoxelGrid
    from .synth.scenes import collate, draw_sample

    grid = VoxelGrid.from_config(crop)
    samples = [draw_sample(rng, scene_cfg, crop) for _ in range(batch_size)]
    b = collate(samples)
    with torch.no_grad():
        feat = view_features(b["heatmaps"], b["pafs"], b["R"], feature_mode)
        x = unproject(
            feat,
            b["K"],
            b["dist"],
            b["R"],
            b["t"],
            b["map_to_image"],
            b["image_size"],
            b["view_mask"],
            grid.centers()[None],
        )
        # Only people near the crop shape its targets (a cheaper, identical result).
        lo, hi = grid.extent
        j = b["joints"]
        margin = 4 * max(sigma, paf_radius)
        lo_t = torch.as_tensor(lo - margin, dtype=j.dtype)
        hi_t = torch.as_tensor(hi + margin, dtype=j.dtype)
        near = ((j >= lo_t) & (j <= hi_t)).all(-1).any(-1)  # (B, P)
        j = torch.where(near[..., None, None], j, torch.full_like(j, float("nan")))
        keep = int(near.sum(1).max().clamp_min(1))
        order = torch.argsort((~near).to(torch.int8), dim=1, stable=True)[:, :keep]
        j = torch.gather(j, 1, order[..., None, None].expand(-1, -1, *j.shape[2:]))
        heat, paf = make_targets(j, grid, sigma, paf_radius)
    stats = {
        "views": float(b["view_mask"].sum(1).float().mean()),
        "people_in_crop": float(near.sum(1).float().mean()),
    }
    return x, torch.cat([heat, paf], 1), stats


def learning_rate(step: int, base: float, decay: float, every: int) -> float:
    return base * decay ** (step // max(1, every))


def run(args: argparse.Namespace) -> int:
    from .model.targets import volumetric_loss_terms
    from .model.volumetric import (
        VolumetricConfig,
        VolumetricNet,
        load_checkpoint,
        save_checkpoint,
        with_front_kernel,
    )
    from .synth.scenes import SceneConfig

    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    if args.init and not args.resume:  # the run writes these two: never over its own input
        from .outfiles import SameFileError, refuse_same

        try:
            for written in (out / "last.pt", out / "state.pt"):
                refuse_same(written, [args.init], "checkpoint")
        except SameFileError as exc:
            print(f"train: --init: {exc} (use --resume to continue a run)", file=sys.stderr)
            return 2
    out.mkdir(parents=True, exist_ok=True)
    device = torch.device(args.device)
    bf16 = resolve_precision(args.precision, args.device) == "bf16"  # the one rule
    grid_cfg = GridConfig(tuple(args.grid), args.voxel_size, (0.0, 0.0, 1.2))
    crop_cfg = GridConfig(tuple(args.crop), args.voxel_size, (0.0, 0.0, 1.2))
    net_cfg = VolumetricConfig(
        feature_mode=args.feature_mode,
        v2v_width=args.v2v_width,
        v2v_front_kernel=args.v2v_front_kernel or 7,
        grid=grid_cfg,
    )
    scene_cfg = SceneConfig(views=tuple(args.views), people=tuple(args.people))
    start, history = 0, []
    last, state_path = out / "last.pt", out / "state.pt"
    if args.resume:
        if not (last.is_file() and state_path.is_file()):
            print(f"train: --resume: {last} or {state_path} not found", file=sys.stderr)
            return 2
        net, net_cfg, _extra = load_checkpoint(last, device)
        from .model.checkpoints import load_weights_only

        state = load_weights_only(state_path)
        start, history = int(state["step"]), list(state.get("history", []))
    elif args.init:
        net, net_cfg, _ = load_checkpoint(args.init, device)
        if args.v2v_front_kernel and args.v2v_front_kernel != net_cfg.v2v_front_kernel:
            net = with_front_kernel(net, args.v2v_front_kernel)
            net_cfg = net.cfg
    else:
        net = VolumetricNet(net_cfg).to(device)
    if bf16:  # (torch's stubs for Module.to lack its documented memory_format keyword)
        net = net.to(memory_format=torch.channels_last_3d)  # type: ignore[call-overload]
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    if args.resume:
        opt.load_state_dict(state["optimizer"])
    every = args.decay_every or max(1, args.steps // 4)
    train_info = {
        k: (list(v) if isinstance(v, (list, tuple)) else v)
        for k, v in vars(args).items()
        if k not in ("resume",)
    }
    print(
        f"train: {args.steps} steps, batch {args.batch_size}, lr {args.lr} x{args.decay} every "
        f"{every} steps, crop {args.crop} of grid {args.grid} at {args.voxel_size} m, "
        f"V2V{net_cfg.v2v_width} ({net_cfg.v2v_front_kernel}^3 front), features {net_cfg.feature_mode}, "
        f"{'bf16 autocast + channels_last_3d' if bf16 else 'fp32'} on {device}, "
        f"torch threads {torch.get_num_threads()}, start step {start}",
        flush=True,
    )

    data = SyntheticBatches(
        scene_cfg,
        crop_cfg,
        net_cfg.feature_mode,
        args.batch_size,
        args.sigma,
        args.paf_radius,
        args.seed,
        start,
    )
    loader = torch.utils.data.DataLoader(
        data,
        batch_size=None,
        num_workers=args.workers,
        prefetch_factor=2 if args.workers else None,
        persistent_workers=False,
    )

    def save(step: int, loss: float) -> None:
        extra = {"step": step, "loss": loss, "train": train_info, "history": history[-2000:]}
        save_checkpoint(last, net, net_cfg, extra)  # atomic, as every output
        with atomic_output(state_path) as tmp:
            torch.save({"step": step, "optimizer": opt.state_dict(), "history": history}, tmp)

    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(
            total=args.steps, initial=start, mininterval=20, file=sys.stderr, dynamic_ncols=False, ncols=100
        )
    net.train()
    t_ckpt = t_log = time.time()
    run_loss, run_heat, run_paf, n_avg = 0.0, 0.0, 0.0, 0
    step = start
    it = iter(loader)
    stop: list[str] = []

    def request_stop(signum: int, _frame: Any) -> None:
        stop.append(signal.Signals(signum).name)  # finish this step, checkpoint, exit 0

    # SIGTERM (kill, a session's end) and SIGINT (Ctrl-C; ignored by shells for `cmd &` jobs,
    # hence SIGTERM too) end the run at a step boundary with a checkpoint: nothing is lost.
    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    while step < args.steps and not stop:
        x, target, stats = next(it)
        x, target = x.to(device), target.to(device)
        if bf16:
            x = x.contiguous(memory_format=torch.channels_last_3d)
        lr = learning_rate(step, args.lr, args.decay, every)
        for g in opt.param_groups:
            g["lr"] = lr
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            pred = net(x)
        terms = volumetric_loss_terms(pred.float(), target, args.loss)
        loss = args.heat_weight_ratio * terms["heat"] + terms["paf"]
        if not torch.isfinite(loss):
            print(f"train: step {step}: non-finite loss {loss.item()}; batch skipped", flush=True)
            opt.zero_grad(set_to_none=True)
            continue
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        run_loss += loss.item()
        run_heat += terms["heat"].item()
        run_paf += terms["paf"].item()
        n_avg += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{loss.item():.5f}", lr=f"{lr:.1e}", refresh=False)
        if step % args.log_every == 0 or step == args.steps:
            now = time.time()
            rec = {
                "step": step,
                "loss": run_loss / n_avg,
                "heat": run_heat / n_avg,
                "paf": run_paf / n_avg,
                "lr": lr,
                "s_per_step": (now - t_log) / n_avg,
                "views": stats["views"],
                "people_in_crop": stats["people_in_crop"],
                "time": time.strftime("%H:%M:%S", time.gmtime(now)),
            }
            history.append(rec)
            print("train: " + json.dumps(rec), flush=True)
            run_loss, run_heat, run_paf, n_avg, t_log = 0.0, 0.0, 0.0, 0, now
        if time.time() - t_ckpt > 60 * args.checkpoint_minutes or step == args.steps:
            save(step, float(history[-1]["loss"]) if history else math.nan)
            t_ckpt = time.time()
            print(f"train: checkpoint {last} at step {step}", flush=True)
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    if bar is not None:
        bar.close()
    if stop:
        save(step, float(history[-1]["loss"]) if history else math.nan)
        print(
            f"train: {stop[0]} at step {step}: checkpoint {last} written; --resume continues from it",
            flush=True,
        )
    return 0

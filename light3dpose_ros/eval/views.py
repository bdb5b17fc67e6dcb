"""`light3dpose eval`: accuracy of the volumetric model against the number of views.

Two benchmarks, both fixed and seeded (the same numbers on every run of the same model):
- synthetic: `--samples` scenes of 1-10 procedural people (people = 1 + i mod 10) inside the
  cube, each seen by a random 10-camera rig; every scene is evaluated with a random subset of
  1, 2, 3, 4, 5 and 10 of its cameras (nested subsets, as the paper's figure 3);
- panoptic_band_gt: the real 3D poses of ../shared/data/panoptic_band_gt (160906_band1/2, 3
  people) seen through that session's real HD cameras (the five demo views 00_03 00_06 00_12
  00_13 00_23, and five more for 10 views).
The 2D maps of both are rendered by synth/render.py with its detector-like noise (seeded): this
measures the volumetric stage and decoder, not the 2D network. Prints MPJPE (cm, mean Euclidean
per joint of matched people) and PCP (%) per number of views as Markdown tables, writes a PNG
plot (the paper's figure 3: accuracy against views) and optionally JSON.

`--tracking` runs the tracking benchmark instead (light3dpose_ros.eval.tracking).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import BACKENDS, PRECISIONS
from ..outfiles import write_text_atomic
from ..textfiles import load_json_unique

PANOPTIC_VIEWS = ("00_03", "00_06", "00_12", "00_13", "00_23", "00_01", "00_09", "00_16", "00_20", "00_27")
DEFAULT_VIEWS = (1, 2, 3, 4, 5, 10)
DECODE_SWITCHES = {  # DecodeConfig field -> help of its --no-FIELD option
    "refine": "decoder output only: no refinement on the 2D heatmaps (decode/refine.py)",
    "complete": "refinement without the completion of missing joints",
    "complete_volume": "complete missing joints from the 2D heatmaps only, not from the network's 3D heatmap",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model",
        default="",
        help="checkpoint (default: the shipped model; 'identity' = the untrained vote-only baseline)",
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="auto", choices=PRECISIONS)
    p.add_argument(
        "--backend",
        default="auto",
        choices=BACKENDS,
        help="runs the V2V: auto (OpenVINO on CPUs, torch on CUDA), torch, ...",
    )
    p.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    p.add_argument("--samples", type=int, default=20, help="synthetic scenes (default 20)")
    p.add_argument(
        "--panoptic-frames",
        type=int,
        default=20,
        help="Panoptic GT frames used, spread over both sequences (default 20 of 40)",
    )
    p.add_argument("--views", type=int, nargs="+", default=list(DEFAULT_VIEWS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--clean", action="store_true", help="render maps without detector noise")
    for field, text in DECODE_SWITCHES.items():
        p.add_argument(f"--no-{field.replace('_', '-')}", action="store_true", help=text)
    p.add_argument("--no-synthetic", action="store_true")
    p.add_argument("--no-panoptic", action="store_true")
    p.add_argument("--data", default="", help="shared data folder (default ../shared/data)")
    p.add_argument("--plot", default="eval_views.png", help="PNG of accuracy vs views ('' = none)")
    p.add_argument("--json", default="", help="write all results to this JSON file")
    p.add_argument(
        "--replot",
        default="",
        metavar="JSON",
        help="only redraw --plot from the JSON of an earlier --json run",
    )
    p.add_argument(
        "--tracking",
        action="store_true",
        help="run the tracking benchmark (light3dpose_ros.eval.tracking) instead",
    )
    try:
        from .tracking.command import add_tracking_arguments
    except ImportError:  # the tracking benchmark is optional
        return
    add_tracking_arguments(p)


def make_estimator(model: str, device: str, precision: str, backend: str = "auto") -> Any:
    """The benchmark's Estimator for ready maps (`Estimator.for_maps`): the model's own grid,
    default decoder, no tracker."""
    from ..config import EstimatorConfig, TrackerConfig
    from ..estimator import Estimator

    cfg = EstimatorConfig(
        device=device, precision=precision, model=model, backend=backend, tracker=TrackerConfig(enabled=False)
    )
    return Estimator.for_maps(cfg, model_grid=True)


def fuse_sample(est: Any, sample: Any, idx: Iterable[int], stamp_ns: int = 0) -> list:
    """The estimator's volumetric half on views `idx` of a rendered synth Sample."""
    from ..types import ViewMaps

    maps = {
        f"{i:02d}_{sample.cameras[i].name}": ViewMaps(
            sample.cameras[i], sample.heatmaps[i], sample.pafs[i], sample.map_to_image[i], stamp_ns
        )
        for i in idx
    }
    return est.fuse(maps, stamp_ns)


def oracle_sample(sample: Any, idx: Iterable[int]) -> np.ndarray:
    """The triangulation oracle on views `idx` of a rendered Sample -> (P, 14, 3).

    Every GT joint is triangulated (geometry.triangulate) from the exact noisy pixels the
    simulated detector reported for that very person in the views that report it: identities
    known, no map quantization, no false positives. Joints reported in fewer than two views are
    missing. What any method that needs two views of a joint can reach on the same maps."""
    from ..geometry import triangulate
    from ..layout import NUM_JOINTS

    idx = list(idx)
    P = len(sample.joints)
    uv = sample.keypoints[idx].reshape(len(idx), P * NUM_JOINTS, 2)
    valid = sample.peaks[idx].reshape(len(idx), P * NUM_JOINTS) > 0
    return triangulate([sample.cameras[i] for i in idx], uv, valid).reshape(P, NUM_JOINTS, 3)


def synthetic_benchmark(
    est: Any, views: Sequence[int], samples: int, seed: int, noise: Any
) -> dict[int, dict]:
    """Metrics per number of views on the fixed synthetic scenes."""
    from ..synth.poses import sample_scene
    from ..synth.rigs import random_rig
    from ..synth.scenes import render_sample
    from .metrics import evaluate

    c = est.grid.center
    preds: dict[int, list] = {v: [] for v in views}
    oracle: dict[int, list] = {v: [] for v in views}
    gts = []
    for i in range(samples):
        rng = np.random.default_rng([seed, i])
        people = sample_scene(rng, 1 + i % 10, (c[0], c[1]), (1.8, 1.8))
        rig = random_rig(rng, max(views), (c[0], c[1]))
        ghosts = sample_scene(rng, 1, (c[0], c[1]), (2.0, 2.0))
        sample = render_sample(rng, people, rig, noise, ghosts)
        perm = rng.permutation(len(rig))
        gts.append(people)
        for v in views:
            preds[v].append(fuse_sample(est, sample, perm[:v]))
            oracle[v].append(oracle_sample(sample, perm[:v]))
    return {v: dict(evaluate(preds[v], gts), oracle=evaluate(oracle[v], gts)) for v in views}


def panoptic_frames(data: Path, count: int) -> list[tuple[str, int, np.ndarray]]:
    """(sequence, frame, GT (P, 14, 3) world metres, NaN = missing) spread over the sequences."""
    from ..calib.panoptic import PANOPTIC_TO_WORLD
    from ..layout import to_cmu14

    out = []
    for seq_dir in sorted((data / "panoptic_band_gt").glob("*")):
        for f in sorted((seq_dir / "hdPose3d_stage1_coco19").glob("body3DScene_*.json")):
            bodies = load_json_unique(f.read_text()).get("bodies", [])
            people = []
            for b in bodies:
                j = np.asarray(b["joints19"], dtype=np.float64).reshape(19, 4)
                xyz = j[:, :3] @ PANOPTIC_TO_WORLD.T / 100.0
                people.append(to_cmu14(np.c_[xyz, j[:, 3]], "panoptic19")[:, :3])
            out.append(
                (
                    seq_dir.name,
                    int(f.stem.split("_")[-1]),
                    np.stack(people) if people else np.zeros((0, 14, 3)),
                )
            )
    if count and count < len(out):
        pick = np.linspace(0, len(out) - 1, count).round().astype(int)
        out = [out[i] for i in pick]
    return out


def panoptic_benchmark(
    est: Any, views: Sequence[int], data: Path, frames: int, seed: int, noise: Any
) -> dict[int, dict]:
    """Metrics per number of views on the real Panoptic poses through the real HD cameras."""
    from ..calib.load import load_calibration
    from ..synth.scenes import render_sample
    from .metrics import evaluate

    views = [v for v in views if v <= len(PANOPTIC_VIEWS)]
    calibs: dict[str, Any] = {}
    preds: dict[int, list] = {v: [] for v in views}
    oracle: dict[int, list] = {v: [] for v in views}
    gts = []
    for k, (seq, _frame, gt) in enumerate(panoptic_frames(data, frames)):
        if seq not in calibs:
            calib = load_calibration(data / "panoptic_band_gt" / seq / f"calibration_{seq}.json")
            calibs[seq] = [calib.cameras[n] for n in PANOPTIC_VIEWS]
        rng = np.random.default_rng([seed, 1000 + k])
        sample = render_sample(rng, gt, calibs[seq], noise)
        gts.append(gt)
        for v in views:
            preds[v].append(fuse_sample(est, sample, range(v)))
            oracle[v].append(oracle_sample(sample, range(v)))
    return {v: dict(evaluate(preds[v], gts), oracle=evaluate(oracle[v], gts)) for v in views}


def table(name: str, results: dict[int, dict]) -> str:
    """A Markdown table: views | MPJPE | PCP | GT / missed / false people | the oracle's."""
    lines = [
        f"**{name}**",
        "",
        "| views | MPJPE (cm) | PCP (%) | GT people | missed | false | oracle MPJPE (cm) | oracle PCP (%) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for v, r in results.items():
        o = r.get("oracle")
        ref = f"{100 * o['mpjpe']:.2f} | {100 * o['pcp']:.1f}" if o else "- | -"
        lines.append(
            f"| {v} | {100 * r['mpjpe']:.2f} | {100 * r['pcp']:.1f} | {r['n_gt']} | "
            f"{r['missed']} | {r['false']} | {ref} |"
        )
    return "\n".join(lines)


def with_oracle(curves: dict[str, dict[int, dict]]) -> dict[str, dict[int, dict]]:
    """The curves of the plot: each benchmark, then each benchmark's oracle ("NAME oracle")."""
    return dict(
        curves, **{f"{name} oracle": {v: r["oracle"] for v, r in c.items()} for name, c in curves.items()}
    )


def write_plot(path: Path, curves: dict[str, dict[int, dict]]) -> Path:
    """PCP (%) and MPJPE (cm) against the number of views, one line per curve (plots.py)."""
    from .plots import write_views_plot

    return write_views_plot(path, curves)


def curves_from_json(path: Path) -> dict[str, dict[int, dict]]:
    """The per-benchmark results of a `--json` file, keyed by number of views."""
    try:
        results = load_json_unique(path.read_text())["results"]
        curves = {name: {int(v): r for v, r in c.items()} for name, c in results.items()}
        for r in (r for c in curves.values() for r in c.values()):
            if not all(isinstance(m[k], (int, float)) for m in (r, r["oracle"]) for k in ("pcp", "mpjpe")):
                raise TypeError("pcp and mpjpe must be numbers")
        return curves
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from exc
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ValueError(
            f"{path}: not the JSON of `light3dpose eval --json` "
            f"(expected 'results': {{benchmark: {{views: metrics and their oracle's}}}})"
        ) from exc


def run(args: argparse.Namespace) -> int:
    from ..outfiles import SameFileError, refuse_same

    try:
        for out, what in ((args.plot, "--plot"), (args.json, "--json")):
            if out:
                refuse_same(out, [args.replot, args.model], what)
    except SameFileError as exc:
        print(f"eval: {exc}", file=sys.stderr)
        return 2
    if args.tracking:
        from .tracking.command import run_tracking_eval

        return run_tracking_eval(args)
    if args.replot:
        try:
            saved = curves_from_json(Path(args.replot))
        except ValueError as exc:
            print(f"eval: {exc}", file=sys.stderr)
            return 2
        print(f"plot: {write_plot(Path(args.plot or 'eval_views.png'), with_oracle(saved))}")
        return 0
    import torch

    from ..synth.render import CLEAN, NoiseConfig
    from ..synth.rigs import data_dir

    if args.threads:
        torch.set_num_threads(args.threads)
    est = make_estimator(args.model, args.device, args.precision, backend=args.backend)
    for field in DECODE_SWITCHES:
        setattr(est.cfg.decode, field, not getattr(args, f"no_{field}"))
    print(est.describe())
    d = est.cfg.decode
    completion = d.refine and d.complete  # what runs: completion needs refine
    from_volume = completion and d.complete_volume
    print(
        f"decoder: refinement on the 2D heatmaps {'on' if d.refine else 'off'}, completion "
        f"{'on' if completion else 'off'}, from the volume {'on' if from_volume else 'off'}"
    )
    noise = CLEAN if args.clean else NoiseConfig()
    data = Path(args.data) if args.data else data_dir()
    curves: dict[str, dict[int, dict]] = {}
    t0 = time.time()
    if not args.no_synthetic:
        curves["synthetic"] = synthetic_benchmark(est, args.views, args.samples, args.seed, noise)
        print(
            table(
                f"synthetic ({args.samples} scenes, 1-10 people, random rigs, "
                f"{'clean' if args.clean else 'noisy'} maps)",
                curves["synthetic"],
            )
        )
        print(f"({time.time() - t0:.0f} s)\n", flush=True)
    if not args.no_panoptic:
        if not (data / "panoptic_band_gt").is_dir():
            print(f"eval: {data / 'panoptic_band_gt'} not found; Panoptic benchmark skipped")
        else:
            t1 = time.time()
            curves["panoptic_band_gt"] = panoptic_benchmark(
                est, args.views, data, args.panoptic_frames, args.seed, noise
            )
            print(
                table(
                    f"panoptic_band_gt ({args.panoptic_frames} frames, 3 people, real HD "
                    f"rig; views in the order {' '.join(PANOPTIC_VIEWS)})",
                    curves["panoptic_band_gt"],
                )
            )
            print(f"({time.time() - t1:.0f} s)\n", flush=True)
    if args.plot and curves:
        print(f"plot: {write_plot(Path(args.plot), with_oracle(curves))}")
    if args.json:

        def slim(r: dict) -> dict:
            return {k: slim(x) if k == "oracle" else x for k, x in r.items() if k != "persons"}

        results = {name: {str(v): slim(r) for v, r in c.items()} for name, c in curves.items()}
        write_text_atomic(
            args.json,
            json.dumps(
                {
                    "model": est.model_source,
                    "refine": est.cfg.decode.refine,
                    "complete": completion,
                    "complete_volume": from_volume,
                    "results": results,
                },
                indent=1,
            ),
        )
        print(f"json: {args.json}")
    return 0

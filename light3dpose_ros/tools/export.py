"""`light3dpose export -o DIR`: the 2D and the volumetric network as ONNX files, each checked.

Each file is checked in onnxruntime (CPU, fp32) against torch fp32 before it is written: the
command prints the max abs difference and fails (writing nothing for that network) when it is
above 1e-4. The 2D check runs two views, so the dynamic batch is exercised. See onnx_io.py for
the inputs, outputs and metadata, and README ("Running on a GPU") for onnxruntime-gpu and
TensorRT.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..outfiles import write_bytes_atomic
from ..runtime import onnx_io


@dataclass
class Exported:
    """One written file and its check."""

    path: Path
    max_abs_diff: float
    what: str


def export_all(
    cfg: object,
    out_dir: Path,
    tolerance: float = onnx_io.PARITY_TOLERANCE,
    inputs: tuple[str | Path | None, ...] = (),
) -> list[Exported]:
    """Export both networks of EstimatorConfig `cfg` into `out_dir` (see the module docstring);
    a file to write that is one of `inputs` (or the model) is refused before anything runs."""
    import dataclasses

    from ..config import to_dict
    from ..estimator import Estimator
    from ..outfiles import refuse_same

    # the torch nets, whole: `speed: auto` would drop 2D stages on CPUs without AMX
    speed = "full" if cfg.speed == "auto" else cfg.speed  # type: ignore[attr-defined]
    cfg = dataclasses.replace(cfg, backend="torch", speed=speed)  # type: ignore[type-var]
    est = Estimator(cfg, {})  # type: ignore[arg-type]
    views = est.views2d
    w, h = views.input_size
    rng = np.random.default_rng(0)
    jobs = [
        (
            f"views2d_{cfg.views2d.backbone}_{w}x{h}.onnx",  # type: ignore[attr-defined]
            lambda: onnx_io.views2d_onnx(views.model, (w, h), to_dict(views.cfg)),
            views.model,
            rng.uniform(0, 255, (2, 3, h, w)).astype(np.float32),
            f"2D {views.cfg.backbone} {w}x{h}, dynamic batch",
        ),
        (
            f"volumetric_v2v{est.net_cfg.v2v_width}_{'x'.join(map(str, est.grid.shape))}.onnx",
            lambda: onnx_io.volumetric_onnx(est.net, est.net_cfg, est.grid.shape, to_dict(cfg.grid)),  # type: ignore[attr-defined]
            est.net,
            rng.uniform(0, 1, (1, est.net_cfg.in_channels, *est.grid.shape)).astype(np.float32),
            f"volumetric V2V{est.net_cfg.v2v_width} {est.net_cfg.feature_mode} from "
            f"{est.model_source}, grid {'x'.join(map(str, est.grid.shape))}",
        ),
    ]
    for name, *_ in jobs:
        refuse_same(out_dir / name, [*inputs, getattr(cfg, "model", None)], "export")
    done = []
    for name, build, model, example, what in jobs:
        path = out_dir / name
        data = build()
        diff = onnx_io.parity(data, model, example)
        if not diff <= tolerance:
            raise onnx_io.ExportError(
                f"{path}: onnxruntime differs from torch fp32 by {diff:.2e} > {tolerance:.0e}; not written"
            )
        write_bytes_atomic(path, data)
        done.append(Exported(path, diff, what))
    return done


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", type=Path, required=True, help="folder for the files")
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="config YAML: 2D input size, grid, model (default: the defaults)",
    )
    parser.add_argument("--model", default=None, help="volumetric checkpoint (overrides config)")


def run(args: argparse.Namespace) -> int:
    import torch

    from ..config import ConfigError, load_config
    from ..estimator import EstimatorError
    from ..model.volumetric import CheckpointError

    try:
        cfg = load_config(args.config).estimator
    except ConfigError as exc:
        print(f"export: {exc}", file=sys.stderr)
        return 2
    if args.model is not None:
        cfg.model = args.model
    cfg.device, cfg.precision = "cpu", "fp32"
    try:
        with torch.inference_mode(False):
            files = export_all(cfg, args.output, inputs=(args.config,))
    except (EstimatorError, CheckpointError, ValueError, OSError) as exc:  # bad input: rc 2
        print(f"export: {exc}", file=sys.stderr)
        return 2
    except onnx_io.ExportError as exc:  # the check failed: not the user's input
        print(f"export: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # the 2D weights loader and the exporter have their own errors
        print(f"export: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    for f in files:
        print(
            f"wrote {f.path} ({f.path.stat().st_size / 1e6:.1f} MB): {f.what}; onnxruntime "
            f"vs torch fp32 max abs diff {f.max_abs_diff:.1e}"
        )
    return 0

"""Cost of the decoder (decode/skeletons.py, peaks.py) and of the refinement (decode/refine.py).

    .venv/bin/python -m bench.bench_refine [--against main] [--people 3,10] [--views 4]
                                           [--reps 15] [--threads 1] [--device cpu] [--clock cpu]
                                           [--bag sample/panoptic_demo] [--bag-sets 3]

The shipped model's volumetric half on rendered noisy maps (synth/) of synthetic people seen by
random cameras: one `Estimator.fuse` per scene records the inputs of the decoder and of the
refinement (with `--bag`, also the first sets of a recorded bag through `light3dpose replay`:
real images, the real 2D network), then each step runs alone `--reps` times. With
`--against REV` the decode/ modules of that git revision are loaded beside this tree's and each
repetition runs both, one after the other, so the two are measured side by side under the same
load (on a shared machine compare ratios, not absolute times; `--clock cpu` counts the thread's
CPU time, which other processes disturb less than the wall clock). Prints the median and best
ms of each, the ratio of the medians and the largest joint difference between the outputs.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib.util
import statistics
import subprocess
import sys
import time
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

import numpy as np
import torch

import light3dpose_ros.decode.refine as refine_mod
import light3dpose_ros.decode.skeletons as skeletons_mod
from light3dpose_ros.eval.views import fuse_sample, make_estimator
from light3dpose_ros.synth.poses import sample_scene
from light3dpose_ros.synth.render import NoiseConfig
from light3dpose_ros.synth.rigs import random_rig
from light3dpose_ros.synth.scenes import render_sample

ROOT = Path(__file__).resolve().parents[1]
P = ParamSpec("P")
R = TypeVar("R")


_MOVED = {"skeleton": "types"}
"""Package modules that older decode/ revisions import under a former name."""


def load_revision(rev: str) -> dict[str, types.ModuleType]:
    """decode/*.py of git revision `rev` as modules light3dpose_ros.decode._rev_<name> (their
    relative imports of each other redirected), the rest of the package shared."""

    def git(*a: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), *a], check=True, capture_output=True, text=True).stdout

    names = [
        Path(p).stem
        for p in git("ls-tree", "--name-only", rev, "light3dpose_ros/decode/").split()
        if p.endswith(".py") and not p.endswith("__init__.py")
    ]
    sources = {n: git("show", f"{rev}:light3dpose_ros/decode/{n}.py") for n in names}
    for n in names:
        for m in names:
            sources[n] = sources[n].replace(f"from .{m} import", f"from ._rev_{m} import")
        for was, now in _MOVED.items():  # modules moved since
            sources[n] = sources[n].replace(f"from ..{was} import", f"from ..{now} import")
    loaded: dict[str, types.ModuleType] = {}
    while len(loaded) < len(names):
        progress = False
        for n in names:
            if n in loaded:
                continue
            full = f"light3dpose_ros.decode._rev_{n}"
            spec = importlib.util.spec_from_loader(full, loader=None)
            mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
            mod.__package__ = "light3dpose_ros.decode"
            sys.modules[full] = mod
            try:
                exec(compile(sources[n], f"{rev}:decode/{n}.py", "exec"), mod.__dict__)
            except ImportError:
                del sys.modules[full]
                continue
            loaded[n], progress = mod, True
        if not progress:
            raise SystemExit(f"bench_refine: cannot load decode/ of {rev}")
    return loaded


class _AnyCameras(dict):
    """Camera tensors readable both ways, by key (older revisions) and by attribute."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError as e:
            raise AttributeError(name) from e


def for_any_revision(args: tuple) -> tuple:
    """refine_joints arguments whose camera tensors (args[2]) any revision can read."""
    cams = args[2]
    if dataclasses.is_dataclass(cams):
        cams = _AnyCameras({f.name: getattr(cams, f.name) for f in dataclasses.fields(cams)})
    return (*args[:2], cams, *args[3:])


def spy(fn: Callable[P, R], keep: Callable[[tuple[Any, ...]], None]) -> Callable[P, R]:
    """fn, handing its positional arguments to keep first. The estimator calls the decoder and
    the refinement with positional arguments only; a keyword would be lost, so it fails."""

    def call(*a: P.args, **kw: P.kwargs) -> R:
        assert not kw, f"{fn.__name__} called with keywords {sorted(kw)}: recorded are positionals"
        keep(a)
        return fn(*a, **kw)

    return call


@contextlib.contextmanager
def recording(
    on_decode: Callable[[tuple[Any, ...]], None], on_refine: Callable[[tuple[Any, ...]], None]
) -> Iterator[None]:
    """While inside, skeletons.decode and refine.refine_joints hand their arguments to
    on_decode and on_refine before they run."""
    real_decode, real_refine = skeletons_mod.decode, refine_mod.refine_joints
    skeletons_mod.decode, refine_mod.refine_joints = spy(real_decode, on_decode), spy(real_refine, on_refine)
    try:
        yield
    finally:
        skeletons_mod.decode, refine_mod.refine_joints = real_decode, real_refine


def record(est: Any, sample: Any, views: int) -> tuple[tuple, tuple]:
    """The (args of decode, args of refine_joints) of one fuse of `sample`."""
    seen: dict[str, tuple] = {}

    def on_decode(a: tuple[Any, ...]) -> None:
        seen["decode"] = a

    def on_refine(a: tuple[Any, ...]) -> None:
        seen["refine"] = a

    with recording(on_decode, on_refine):
        fuse_sample(est, sample, range(views))
    return seen["decode"], seen["refine"]


def record_bag(bag: str, sets: int) -> list[tuple[str, tuple, tuple]]:
    """(label, args of decode, args of refine_joints) of the first `sets` sets of a recorded
    bag, through `light3dpose replay` (the real 2D network on its images)."""
    import io
    import tempfile

    from light3dpose_ros.bags import replay

    seen: list[dict[str, tuple]] = []

    def on_decode(a: tuple[Any, ...]) -> None:
        seen.append({"decode": a})

    def on_refine(a: tuple[Any, ...]) -> None:
        seen[-1]["refine"] = a

    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    with tempfile.TemporaryDirectory() as tmp:
        args = parser.parse_args([bag, "-o", f"{tmp}/out.mcap", "--no-track", "--no-progress"])
        with recording(on_decode, on_refine), contextlib.redirect_stdout(io.StringIO()):
            replay.run(args)
    return [
        (f"{Path(bag).name} set {i}", d["decode"], d["refine"])
        for i, d in enumerate(seen[:sets])
        if "refine" in d
    ]


def joint_difference(a: list, b: list) -> float:
    """Largest joint distance (mm) between two outputs of as many people; inf otherwise."""
    if len(a) != len(b):
        return float("inf")
    if not a:
        return 0.0
    ja, jb = np.stack([p.joints for p in a]), np.stack([p.joints for p in b])
    if not np.array_equal(np.isnan(ja), np.isnan(jb)):
        return float("inf")
    return float(np.nan_to_num(1e3 * np.abs(ja - jb)).max())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--against", default="", help="git revision to compare with (e.g. main)")
    p.add_argument("--people", default="3,10")
    p.add_argument("--views", default="4")
    p.add_argument("--reps", type=int, default=15)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument(
        "--bag",
        default="",
        help="also time the maps of a recorded bag's first sets "
        "(e.g. sample/panoptic_demo: real images through the 2D network)",
    )
    p.add_argument("--bag-sets", type=int, default=3)
    p.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall: perf_counter; cpu: this thread's CPU time (CPU devices)",
    )
    args = p.parse_args()
    from bench.machine import machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)
    clock = time.thread_time if args.clock == "cpu" else time.perf_counter
    torch.set_num_threads(args.threads)
    est = make_estimator("", args.device, "auto")
    rev = load_revision(args.against) if args.against else {}
    print(
        f"{est.describe()}\ntorch threads {args.threads}, {args.reps} repetitions, "
        f"{args.clock} clock" + (f", against {args.against}" if rev else "") + "\n"
    )
    print(
        "| maps | views | decoded | step | median ms | best ms |"
        + (f" {args.against} median ms | {args.against} best ms | x faster | max diff mm |" if rev else "")
    )
    print("|---:|---:|---:|---|---:|---:|" + ("---:|---:|---:|---:|" if rev else ""))
    rng = np.random.default_rng(0)
    cases: list[tuple[str, tuple, tuple]] = []
    for people in (int(x) for x in args.people.split(",")):
        for views in (int(x) for x in args.views.split(",")):
            gt = sample_scene(rng, people, (0.0, 0.0), (1.8, 1.8))
            sample = render_sample(rng, gt, random_rig(rng, views), NoiseConfig())
            cases.append((f"synthetic, {people} people", *record(est, sample, views)))
    if args.bag:
        cases += record_bag(args.bag, args.bag_sets)
        torch.set_num_threads(args.threads)  # replay sets its own
    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)
    for label, dec_args, ref_args in cases:
        ref_args = for_any_revision(ref_args)
        views = ref_args[1].shape[1]
        steps: dict[str, tuple[Callable, Callable | None, tuple]] = {
            "decoder": (skeletons_mod.decode, rev["skeletons"].decode if rev else None, dec_args),
            "refine": (refine_mod.refine_joints, rev["refine"].refine_joints if rev else None, ref_args),
        }
        for name, (new, old, step_args) in steps.items():
            times: dict[str, list[float]] = {"new": [], "old": []}
            outs: dict[str, Any] = {}
            for rep in range(args.reps + 1):  # the first: warm-up
                for key, fn in (("new", new), ("old", old)):
                    if fn is None:
                        continue
                    sync()
                    t0 = clock()
                    outs[key] = fn(*step_args)
                    sync()
                    if rep:
                        times[key].append(1e3 * (clock() - t0))
            med = statistics.median(times["new"])
            row = f"| {label} | {views} | {len(ref_args[0])} | {name} | {med:.2f} | {min(times['new']):.2f} |"
            if old is not None:
                old_med = statistics.median(times["old"])
                row += (
                    f" {old_med:.2f} | {min(times['old']):.2f} | {old_med / med:.2f} | "
                    f"{joint_difference(outs['new'], outs['old']):.3f} |"
                )
            print(row, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`light3dpose lift`: 3D skeletons from any 2D detector's keypoints (bring your own detector).

    light3dpose lift --cameras CAMS.yaml --detections IN.jsonl --output OUT.jsonl
        [--config FILE] [--no-track] [--space-center X Y Z] [--space-size SX SY SZ]
        [--model PATH] [--device cpu|cuda] [--max-people N]      (IN, OUT may be '-')

Input, one JSON object per line:
    {"stamp_ns": int, "views": {"<camera>": [{"layout": "coco18" | "coco17" | "body25" | "cmu14",
                                              "keypoints": [[x, y, score], ...]}, ...]}}
pixels of that camera's image; score 0 = missing joint; a view may list no people (it still
counts: a camera that sees nobody votes against people in its field of view).
Output, one line per good input line:
    {"stamp_ns": int, "people": [{"id": int, "score": float,
                                  "joints": [[x, y, z, score] or null, ... 14, CMU14 order]}]}
world metres. Each detection is rendered into the same CMU14 maps the 2D stage gives (stride 8
of the 656x368 letterboxed input; synth/render.py): a Gaussian of the real network's median
peak height per joint with score >= --min-score, a PAF for every limb with both joints. Scores
of different detectors are not comparable, so they only decide presence. Then the usual
volumetric stage and decoder run (the Estimator's `fuse`), with the config YAML of replay
(`--config`: estimator decode, grid, tracker). Lines are one sequence in stamp order: the tracker
(on by default, `--no-track` for unrelated frames) gives every person a stable id and smoothed
joints; a person is reported from its `tracker.birth_frames`-th frame on. Without tracking `id`
is the person's index in the line. Malformed lines (and lines with more than `--max-people`
people in a view) are reported on stderr with their line number and skipped; the run goes on,
and the closing summary counts them by kind, and the joints ignored (non-finite, beyond 1e7 px,
score below --min-score). When every line is malformed the command fails (rc 2, no output).
`-` reads stdin / writes stdout; to stdout or a FIFO each line is flushed when it is done, so a
process downstream reads skeletons while the detector still runs. Ctrl-C and SIGTERM keep every
finished line and print the summary (rc 130 / 143).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO, TextIO

import numpy as np

from ..config import BACKENDS, PRECISIONS, SPEEDS
from ..layout import LAYOUT_SIZES, LayoutError, to_cmu14
from ..textfiles import load_json_unique

LIFT_LAYOUTS = ("coco18", "coco17", "body25", "cmu14")


class LineError(ValueError):
    """A malformed input line (the message says what is wrong; `kind` and `camera` group it in
    the summary)."""

    def __init__(self, message: str, kind: str = "malformed", camera: str | None = None) -> None:
        super().__init__(message)
        self.kind, self.camera = kind, camera


MAX_STAMP_NS = (1 << 63) - 1
DEFAULT_MAX_PEOPLE = 50  # per view and line: a line of many thousands of people would take minutes
MAX_PIXELS = 1e7  # |x| or |y| beyond this is no pixel of any camera
# kinds of ignored joints, in the order the summary names them
JOINT_KINDS = ("non-finite", f"beyond {MAX_PIXELS:.0e} px", "score below --min-score")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cameras", required=True, help="calibration (our YAML, Panoptic or VoxelPose JSON)")
    p.add_argument(
        "--detections",
        required=True,
        help="input JSONL ('-' = stdin; a FIFO or /dev/stdin is read as it is written)",
    )
    p.add_argument(
        "--output",
        required=True,
        help="output JSONL ('-' = stdout; to stdout or "
        "a FIFO each line is flushed as it is done, a file is renamed into place "
        "when complete)",
    )
    p.add_argument(
        "--space-center",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        default=None,
        help="centre of the voxel grid (default: the calibration's space, else the model's grid centre)",
    )
    p.add_argument(
        "--space-size",
        type=float,
        nargs=3,
        metavar=("SX", "SY", "SZ"),
        default=None,
        help="size of the space in metres (default: the model's grid); the grid is "
        "enlarged to cover it at the model's voxel size",
    )
    p.add_argument(
        "--config", default=None, help="config YAML (the same as replay's: estimator decode / grid / tracker)"
    )
    p.add_argument(
        "--no-track", action="store_true", help="no tracking: every line on its own, id = index in the line"
    )
    p.add_argument(
        "--model", default=None, help="volumetric checkpoint (default: the config's, else the shipped one)"
    )
    p.add_argument("--device", default=None, help="cpu, cuda (default: the config's)")
    p.add_argument("--precision", default=None, choices=PRECISIONS)
    p.add_argument(
        "--backend",
        default=None,
        choices=BACKENDS,
        help="runs the V2V (default: the config's, auto = OpenVINO on CPUs)",
    )
    p.add_argument(
        "--speed",
        default=None,
        choices=SPEEDS,
        help="estimator.speed (default: the config's): fast = the V2V in int8 "
        "(OpenVINO), about 2x faster, opt-in (docs/performance.md)",
    )
    p.add_argument(
        "--min-score",
        type=float,
        default=0.05,
        help="keypoints with a lower score are missing (default 0.05)",
    )
    p.add_argument(
        "--max-people",
        type=int,
        default=DEFAULT_MAX_PEOPLE,
        help="a line with more people in one view is skipped as malformed "
        f"(default {DEFAULT_MAX_PEOPLE}; the cost grows with the people)",
    )


def parse_line(
    text: str,
    cameras: dict[str, Any],
    min_score: float,
    max_people: int = DEFAULT_MAX_PEOPLE,
    ignored: dict[str, int] | None = None,
) -> tuple[int, dict[str, list[np.ndarray]]]:
    """One input line -> (stamp_ns, {camera: [CMU14 (14, 3) x, y, score; NaN = missing]}).
    Joints that are non-finite, absurdly far or below `min_score` count as missing; `ignored`
    (if given) adds up how many of each kind (JOINT_KINDS, and "people with no joint")."""
    try:
        obj = load_json_unique(text)
    except json.JSONDecodeError as exc:
        if exc.pos >= len(text.rstrip()):
            raise LineError(
                f"not valid JSON: the line ends early (cut short?) at column {exc.colno}", "json"
            ) from exc
        raise LineError(f"not valid JSON ({exc.msg} at column {exc.colno})", "json") from exc
    except (RecursionError, ValueError) as exc:  # nesting too deep; an int of > 4300 digits
        raise LineError(f"not valid JSON ({type(exc).__name__}: {str(exc)[:80]})", "json") from exc
    if not isinstance(obj, dict):
        raise LineError(f"expected a JSON object, got {type(obj).__name__}", "json")
    stamp = obj.get("stamp_ns")
    if isinstance(stamp, bool) or not isinstance(stamp, int) or not 0 <= stamp <= MAX_STAMP_NS:
        raise LineError(
            f"key 'stamp_ns': expected an integer in 0..2^63-1 (nanoseconds), got {stamp!r}"[:200], "stamp"
        )
    views = obj.get("views")
    if not isinstance(views, dict):
        raise LineError(
            f"key 'views': expected an object camera -> list of people, got {type(views).__name__}", "views"
        )
    out: dict[str, list[np.ndarray]] = {}
    for name, people in views.items():
        if name not in cameras:
            raise LineError(
                f"views: camera {name!r} is not in the calibration (it has {sorted(cameras)})",
                "unknown camera",
                str(name)[:40],
            )
        if not isinstance(people, list):
            raise LineError(
                f"views.{name}: expected a list of people, got {type(people).__name__}", "views", name
            )
        if len(people) > max_people:
            raise LineError(
                f"views.{name}: {len(people)} people, more than --max-people {max_people}",
                "too many people",
                name,
            )
        out[name] = []
        for i, person in enumerate(people):
            where = f"views.{name}[{i}]"
            if not isinstance(person, dict):
                raise LineError(f"{where}: expected an object with 'layout' and 'keypoints'", "person", name)
            layout = person.get("layout")
            if layout not in LIFT_LAYOUTS:
                raise LineError(
                    f"{where}.layout: expected one of {list(LIFT_LAYOUTS)}, got {layout!r}"[:200],
                    "layout",
                    name,
                )
            kp = person.get("keypoints")
            n = LAYOUT_SIZES[layout]
            if (
                not isinstance(kp, list)
                or len(kp) != n
                or not all(isinstance(k, list) and len(k) == 3 for k in kp)
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for k in kp for v in k)
            ):
                raise LineError(
                    f"{where}.keypoints: expected {n} [x, y, score] number triples for layout {layout!r}",
                    "keypoints",
                    name,
                )
            try:
                arr = np.asarray(kp, dtype=np.float64)
            except OverflowError as exc:
                raise LineError(
                    f"{where}.keypoints: a number too large for a float64", "keypoints", name
                ) from exc
            nonfinite = ~np.all(np.isfinite(arr), axis=1)
            far = ~nonfinite & (np.abs(arr[:, :2]) > MAX_PIXELS).any(axis=1)
            arr[nonfinite | far] = [0.0, 0.0, 0.0]  # non-finite or absurd: a missing joint
            low = ~(nonfinite | far) & ~(arr[:, 2] >= min_score) & (arr[:, 2] != 0)
            arr[~(arr[:, 2] >= min_score), 2] = 0.0
            if ignored is not None:
                for kind, mask in zip(JOINT_KINDS, (nonfinite, far, low)):
                    ignored[kind] = ignored.get(kind, 0) + int(mask.sum())
                if not (arr[:, 2] > 0).any():
                    ignored["people with no joint"] = ignored.get("people with no joint", 0) + 1
            try:
                out[name].append(to_cmu14(arr, layout))
            except LayoutError as exc:
                raise LineError(f"{where}: {exc}", "layout", name) from exc
    return int(stamp), out


def render_detections(camera: Any, people: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CMU14 keypoints (x, y, score) of one view -> heatmaps, PAFs, map_to_image (the map
    contract), drawn with the real 2D network's typical peak heights and widths."""
    from ..synth.render import PAF_MAGNITUDE, PEAK_MEDIAN, image_to_map, letterbox_map_to_image, render_maps

    A, shape = letterbox_map_to_image(camera.width, camera.height)
    if people:
        kp = np.stack(people)  # (P, 14, 3)
    else:
        kp = np.full((0, 14, 3), np.nan)
    present = np.all(np.isfinite(kp), axis=-1) & (np.nan_to_num(kp[..., 2]) > 0)
    uv = image_to_map(kp[..., :2], A)
    peaks = np.where(present, PEAK_MEDIAN[None, :], 0.0)
    # "weighted": copies of one person (a detector repeating itself) render as one person
    heat, paf = render_maps(uv, peaks, shape, paf_magnitude=PAF_MAGNITUDE, paf_overlap="weighted")
    return heat, paf, A


def build_estimator(args: argparse.Namespace, calib: Any) -> Any:
    """The Estimator of the config (CLI options override it), the checkpoint loaded once."""
    from ..config import load_config
    from ..estimator import Estimator

    cfg = load_config(args.config).estimator
    cfg.model = cfg.model if args.model is None else args.model
    cfg.device = args.device or cfg.device
    cfg.precision = args.precision or cfg.precision
    cfg.backend = args.backend or cfg.backend
    cfg.speed = args.speed or cfg.speed
    cfg.tracker.enabled = cfg.tracker.enabled and not args.no_track
    from ..calib.rig import check_space_center, check_space_size

    if args.space_center is not None:
        check_space_center(args.space_center, "--space-center")
    if args.space_size is not None:
        check_space_size(args.space_size, "--space-size")
    if not 0 <= args.min_score < math.inf:
        raise ValueError(f"--min-score: expected a finite number >= 0, got {args.min_score}")
    try:
        return Estimator.for_maps(
            cfg, space=calib.space, space_center=args.space_center, space_size=args.space_size
        )
    except ValueError as exc:
        if args.space_size is None and calib.space is not None:  # the file's space
            raise ValueError(f"{calib.source}: key 'space': {exc}") from exc
        raise


def _summary(rejected: dict[tuple[str, str | None], list[int]]) -> str:
    """'3 malformed line(s) skipped: 4, 7, 9 (2 json, 1 keypoints on camera c1)'."""
    lines = sorted(n for v in rejected.values() for n in v)
    if not lines:
        return "0 malformed line(s) skipped"
    shown = ", ".join(map(str, lines[:20])) + (" ..." if len(lines) > 20 else "")
    kinds = ", ".join(
        f"{len(v)} {kind}" + (f" on camera {camera}" if camera else "")
        for (kind, camera), v in sorted(rejected.items(), key=lambda kv: kv[1][0])
    )
    return f"{len(lines)} malformed line(s) skipped: {shown} ({kinds})"


def _ignored_summary(ignored: dict[str, int]) -> str:
    """'; joints ignored: 14 non-finite, 28 score below --min-score; 2 people with no usable
    joint' ('' when nothing was ignored)."""
    joints = ", ".join(f"{ignored[k]} {k}" for k in JOINT_KINDS if ignored.get(k))
    people = ignored.get("people with no joint", 0)
    return (f"; joints ignored: {joints}" if joints else "") + (
        f"; {people} people with no usable joint" if people else ""
    )


def _is_stream(path: str) -> bool:
    """Stdout ('-') or an existing non-regular file (a FIFO, /dev/stdout, a terminal): written
    in place line by line, since renaming a file onto it would replace the pipe."""
    if path == "-":
        return True
    try:
        return Path(path).exists() and not Path(path).is_file()
    except OSError:
        return False


@contextmanager
def _open_output(path: str) -> Iterator[TextIO]:
    """The output as text: stdout / a FIFO as is; a file through outfiles.atomic_output."""
    from ..outfiles import atomic_output

    if path == "-":
        yield sys.stdout
        sys.stdout.flush()
    elif _is_stream(path):
        with open(path, "w") as f:
            try:
                yield f
            except BrokenPipeError:  # closed by its reader: closing would raise again
                _silence(f)
                raise
    else:
        with atomic_output(path, keep_on_interrupt=True) as tmp, tmp.open("w") as f:
            yield f


def _silence(stream: TextIO) -> None:
    """Point a stream whose reader went away at /dev/null, so that closing it (and, for
    stdout, the interpreter's exit) does not fail on the lost pipe."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, stream.fileno())
    finally:
        os.close(devnull)


@contextmanager
def _open_input(path: str) -> Iterator[BinaryIO]:
    if path == "-":
        yield sys.stdin.buffer
    else:
        with open(path, "rb") as f:
            yield f


def _lift(
    est: Any, cams: dict[str, Any], views: dict[str, list[np.ndarray]], stamp: int
) -> list[dict[str, Any]]:
    """One line's people: the detections rendered into maps, fused, as output records."""
    from ..types import ViewMaps

    maps = {}
    for cam, people in views.items():
        heat, paf, A = render_detections(cams[cam], people)
        maps[cam] = ViewMaps(cams[cam], heat, paf, A, stamp)
    out = []
    for i, person in enumerate(est.fuse(maps, stamp)):
        rec = person.to_json()
        rec["id"] = i if person.id < 0 else int(person.id)
        out.append(rec)
    return out


class AllMalformed(ValueError):
    """Every line of the input was malformed: nothing to lift (rc 2, no output written)."""


def run(args: argparse.Namespace) -> int:
    from ..calib.load import load_calibration
    from ..calib.rig import CalibrationError
    from ..config import ConfigError
    from ..interrupts import stop_rc, stop_words
    from ..model.volumetric import CheckpointError
    from ..outfiles import SameFileError, refuse_same

    try:
        refuse_same(args.output, [args.detections, args.cameras, args.config, args.model], "--output")
        calib = load_calibration(args.cameras)
    except (CalibrationError, SameFileError) as exc:
        print(f"lift: {exc}", file=sys.stderr)
        return 2
    name = "stdin" if args.detections == "-" else args.detections
    if args.detections != "-" and (not Path(args.detections).exists() or Path(args.detections).is_dir()):
        print(f"lift: {name}: detections file not found", file=sys.stderr)
        return 2
    if args.max_people < 1:
        print(f"lift: --max-people: expected an integer >= 1, got {args.max_people}", file=sys.stderr)
        return 2
    try:
        est = build_estimator(args, calib)
    except (ConfigError, CheckpointError, ValueError) as exc:
        print(f"lift: {exc}", file=sys.stderr)
        return 2
    print(est.describe(), file=sys.stderr)
    cams = calib.cameras
    written, stopped, total = 0, None, 0
    rejected: dict[tuple[str, str | None], list[int]] = {}
    ignored: dict[str, int] = {}
    try:
        with _open_output(args.output) as fout, _open_input(args.detections) as fin:
            try:
                for number, raw in enumerate(fin, start=1):
                    try:
                        line = raw.decode("utf-8")
                        if not line.strip():
                            continue
                        total += 1
                        stamp, views = parse_line(line, cams, args.min_score, args.max_people, ignored)
                    except (LineError, UnicodeDecodeError) as exc:
                        if isinstance(exc, UnicodeDecodeError):
                            exc = LineError(
                                f"not UTF-8 text (byte {exc.start}: "
                                f"{exc.object[exc.start : exc.start + 1]!r})",
                                "encoding",
                            )
                        print(f"lift: {name}:{number}: {exc}; line skipped", file=sys.stderr)
                        rejected.setdefault((exc.kind, exc.camera), []).append(number)
                        continue
                    fout.write(
                        json.dumps({"stamp_ns": stamp, "people": _lift(est, cams, views, stamp)}) + "\n"
                    )
                    fout.flush()  # a reader downstream gets each line as it is done
                    written += 1
                if total and not written:
                    raise AllMalformed(f"{name}: all {total} line(s) malformed; nothing written")
            except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM: keep every finished line
                stopped = exc
    except BrokenPipeError:  # the reader (`| head`) has what it wanted
        if args.output == "-":
            _silence(sys.stdout)
        print(
            f"lift: the reader of {'stdout' if args.output == '-' else args.output} closed "
            f"it after {written} line(s); stopped",
            file=sys.stderr,
        )
        return 0
    except AllMalformed as exc:
        print(f"lift: {_summary(rejected)}{_ignored_summary(ignored)}", file=sys.stderr)
        print(f"lift: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # while the output was opened or renamed into place
        stopped = exc
    where = "stdout" if args.output == "-" else args.output
    kept = args.output == "-" or Path(args.output).exists()
    print(
        f"lift: wrote {written} line(s) to {where}; {_summary(rejected)}"
        f"{_ignored_summary(ignored)}"
        + (
            f"; {stop_words(stopped)}: "
            + ("the output holds every line before it" if kept else "no output written")
            if stopped is not None
            else ""
        ),
        file=sys.stderr,
    )
    return 0 if stopped is None else stop_rc(stopped)

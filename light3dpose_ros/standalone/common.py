"""What `video` and `live` share: their estimator and output options, the config overrides, the
Estimator built the replay way, and SIGTERM handled like Ctrl-C (outputs closed cleanly)."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..calib.rig import Calibration, CalibrationError
from ..config import BACKENDS, PRECISIONS, Config, command_line_overrides, load_config
from ..geometry import Camera
from ..mocap.series import AXES, UNITS
from ..msgs.names import WORLD_FRAME
from .outputs import OutputError, OutputOptions, Outputs


def add_output_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("outputs (any subset)")
    g.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="results as MCAP (the topics of replay; Foxglove opens it)",
    )
    g.add_argument("--jsonl", type=Path, default=None, help="results as JSONL (lift's format)")
    g.add_argument(
        "--trc",
        type=Path,
        default=None,
        help="OpenSim TRC: one file per person, OUT_P<id>.trc (or OUT.trc with --person)",
    )
    g.add_argument("--person", type=int, default=None, help="the one person id of --trc")
    g.add_argument(
        "--c3d", type=Path, default=None, help="C3D: one point per joint and person, labelled P<id>_<joint>"
    )
    g.add_argument("--units", choices=tuple(UNITS), default="m", help="units of TRC and C3D (default m)")
    g.add_argument(
        "--trc-axes",
        choices=AXES,
        default="opensim",
        help="opensim: Y up, (X, Y, Z) = our (y, z, x); world: our z-up frame (default opensim)",
    )
    g.add_argument("--c3d-axes", choices=AXES, default="world", help="axes of the C3D (default world: z up)")
    g.add_argument(
        "--overlay", type=Path, default=None, help="the contact sheet of every set as a video (.mp4)"
    )
    g.add_argument(
        "--include-images",
        action="store_true",
        help="the MCAP also holds every camera's images (JPEG) and CameraInfo of each set",
    )
    g.add_argument(
        "--foxglove",
        default=None,
        metavar="[HOST:]PORT",
        help="serve a live Foxglove view on ws://HOST:PORT (default host 127.0.0.1; port 0 picks a free one)",
    )
    g.add_argument("--frame-id", default=WORLD_FRAME, help="world frame id of the results")


def output_options(args: argparse.Namespace) -> OutputOptions:
    return OutputOptions(
        mcap=args.output,
        jsonl=args.jsonl,
        trc=args.trc,
        c3d=args.c3d,
        overlay=args.overlay,
        person=args.person,
        units=args.units,
        trc_axes=args.trc_axes,
        c3d_axes=args.c3d_axes,
        include_images=args.include_images,
        frame_id=args.frame_id,
        foxglove=args.foxglove,
    )


def add_estimator_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("estimator (override the config)")
    g.add_argument("--config", type=Path, default=None, help="config YAML (estimator, sync)")
    g.add_argument("--device", default=None, help="cpu, cuda, cuda:1")
    g.add_argument("--model", default=None, help="volumetric checkpoint")
    g.add_argument("--backend", default=None, choices=BACKENDS, help="runs the 2D net + V2V (default auto)")
    g.add_argument("--precision", default=None, choices=PRECISIONS)
    g.add_argument(
        "--no-track", action="store_true", help="no tracking: every set on its own (id = index in the set)"
    )
    g.add_argument(
        "--min-cameras", type=int, default=None, help="sets with at least this many cameras (0 = all)"
    )


def load_config_with_overrides(args: argparse.Namespace) -> Config:
    """The config file (or the defaults) with the command line's overrides."""
    return command_line_overrides(
        load_config(args.config),
        args.device,
        args.model,
        args.backend,
        args.precision,
        not args.no_track,
        args.min_cameras,
    )


def build_estimator(cfg: Config, calibration: Calibration, cameras: Mapping[str, Camera]) -> Any:
    """The Estimator on the calibration's space (the nodes' rule), its 2D stage loaded now."""
    from ..estimator import Estimator, SpaceError

    try:
        est = Estimator(cfg.estimator, dict(cameras), space=calibration.space)
    except SpaceError as exc:
        raise CalibrationError(f"{calibration.source}: key 'space': {exc}") from exc
    _ = est.views2d  # missing 2D weights: an error now, not at the first set
    return est


def setup_errors() -> tuple[type[Exception], ...]:
    """The errors a command's setup reports in one line (rc 2): calibration, config, inputs,
    outputs, the Foxglove view, the Estimator and its checkpoint."""
    from ..config import ConfigError
    from ..estimator import EstimatorError
    from ..media.video import MediaError
    from ..model.volumetric import CheckpointError
    from .foxglove_view import FoxgloveError
    from .outputs import OutputError

    return (
        CalibrationError,
        ConfigError,
        MediaError,
        OutputError,
        FoxgloveError,
        EstimatorError,
        CheckpointError,
    )


def close_outputs(outputs: Outputs, label: str, stop: Callable[[], None] | None = None) -> list[Path] | None:
    """`stop()` (if given), then the outputs closed complete, a second SIGTERM ignored meanwhile;
    the files written, or None after an OutputError (printed as `label: error`)."""
    try:
        with sigterm_as_interrupt(ignore=True):  # a second SIGTERM may not cut it short
            if stop is not None:
                stop()
            return outputs.close(keep=True)
    except OutputError as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        return None


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C so every output is closed."""


@contextmanager
def sigterm_as_interrupt(ignore: bool = False) -> Iterator[None]:
    """Within the block SIGTERM raises `Terminated` (a KeyboardInterrupt) in the main thread;
    `ignore`: SIGTERM is ignored (while outputs are being closed)."""

    def handler(signum: int, frame: Any) -> None:
        raise Terminated()

    try:
        old = signal.signal(signal.SIGTERM, signal.SIG_IGN if ignore else handler)
    except ValueError:  # not the main thread: leave the signal alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)

"""`light3dpose eval --tracking`: its options and the run that prints the tables."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...config import TrackerConfig
from .benchmark import evaluate, write_plot
from .tables import format_tables, goals_met, summary_line


def add_tracking_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `light3dpose eval --tracking` (all prefixed, so they never clash)."""
    g = parser.add_argument_group("tracking (--tracking)")
    g.add_argument(
        "--tracking-fps", type=float, default=15.0, help="frame rate of the synthetic sequences (default 15)"
    )
    g.add_argument("--tracking-seed", type=int, default=0, help="random seed (default 0)")
    g.add_argument(
        "--tracking-plot",
        type=Path,
        default=Path("tracking_eval.png"),
        help="PNG written with trajectories and a joint's raw/smoothed/GT curve",
    )
    g.add_argument(
        "--tracking-sweep",
        type=str,
        default="10,30",
        help="other frame rates for a one-line-each smoothing summary ('' = none)",
    )
    g.add_argument(
        "--tracking-config",
        type=Path,
        default=None,
        help="YAML config whose estimator.tracker section is used (default: defaults)",
    )


def run_tracking_eval(args: argparse.Namespace) -> int:
    """Print the tracking tables, write the plot; 0 when the goals are met, 1 otherwise."""
    from ...config import load_config

    fps = float(getattr(args, "tracking_fps", 15.0))
    seed = int(getattr(args, "tracking_seed", 0))
    cfg_path = getattr(args, "tracking_config", None)
    cfg = load_config(cfg_path).estimator.tracker if cfg_path else TrackerConfig()
    reports = evaluate(cfg, fps=fps, seed=seed)
    print(format_tables(reports, fps))
    sweep = [float(v) for v in str(getattr(args, "tracking_sweep", "") or "").split(",") if v]
    if sweep:
        print(
            f"\nBy frame rate (all sequences): {'fps':>5}{'IDSW':>6}{'MOTA':>7}"
            f"{'jitter ratio':>14}{'MPJPE raw':>11}{'smoothed':>9}{'lag':>6}"
        )
        for f in sorted({fps, *sweep}):
            print(
                "                              "
                + summary_line(reports if f == fps else evaluate(cfg, fps=f, seed=seed), f)
            )
    plot = getattr(args, "tracking_plot", Path("tracking_eval.png"))
    if plot:
        print(f"plot: {write_plot(reports, Path(plot))}")
    ok = goals_met(reports)
    print(f"goals at {fps:g} fps: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m light3dpose_ros.eval.tracking.command", description=__doc__.splitlines()[0]
    )
    add_tracking_arguments(parser)
    return run_tracking_eval(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())

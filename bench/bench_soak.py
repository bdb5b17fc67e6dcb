"""Soak: fake cameras + the node for N minutes; memory and the node's own diagnostics sampled.

    .venv/bin/python -m bench.bench_soak [--minutes 2] [--cameras 3] [--rate 5]
                                         [--size 480x270] [--bad-camera-after 0.5]

The node runs in its own process with the demo rig (Panoptic frame 00004500 resized to --size,
published at --rate Hz by `ros.fake_cameras`); this process listens to /diagnostics and the
results and reads the node's RSS from /proc every --sample seconds. Half-way through
(--bad-camera-after, fraction of the run; 0 = never) one camera's clock jumps 10 years ahead
for 10 s, then it is fed bad input (wrong encoding, short data, NaN CameraInfo: the fake rig's
`clock` and `bad` commands) and stopped, so the soak also covers the recovery paths. Prints: RSS first/last/max and its slope in MB per hour
(least squares over the samples after the first --warmup seconds), results per second,
sets per second from the node's own count, and every drop / rejection counter by reason.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from bench.rosgraph import cameras_command, node_command, ros_env, stop_graph

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "panoptic_demo"
CALIB = DATA / "camera_parameters.json"
CAMERAS = ["00_12", "00_13", "00_03", "00_06", "00_23"]
FRAME = "00004500"


def rss_mb(pid: int) -> float:
    """Resident set size of a process (MB), from /proc (Linux)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def soak(args: argparse.Namespace) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor

    names = CAMERAS[: args.cameras]
    env = dict(os.environ, **ros_env(args.domain))
    node = subprocess.Popen(
        node_command(CALIB, names, [], {"min_cameras": str(len(names) - 1)}),
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cams = subprocess.Popen(
        cameras_command(CALIB, DATA, names, FRAME, args.size, args.rate),
        cwd=ROOT,
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    control = cams.stdin
    assert control is not None  # stdin=PIPE

    def tell(command: str) -> None:
        """One line to the fake cameras' control input."""
        control.write(command + "\n")
        control.flush()

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain)
    listener = rclpy.create_node("soak_listener", context=ctx)
    results: list[float] = []
    diags: list[tuple[float, dict[str, str]]] = []
    listener.create_subscription(PoseArray, "/light3dpose/poses", lambda m: results.append(time.time()), 10)

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            diags.append(
                (
                    time.time(),
                    {kv.key: kv.value for kv in status.values}
                    | {
                        "_level": str(
                            int.from_bytes(status.level, "little")
                            if isinstance(status.level, bytes)
                            else status.level
                        ),
                        "_message": status.message,
                    },
                )
            )

    listener.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(listener)
    samples: list[tuple[float, float]] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(args.sample):
            if node.poll() is None:
                samples.append((time.time(), rss_mb(node.pid)))

    threading.Thread(target=sample, daemon=True).start()
    t0 = time.time()
    bad_at = t0 + args.bad_camera_after * 60 * args.minutes if args.bad_camera_after else None
    try:
        while time.time() < t0 + 60 * args.minutes and node.poll() is None:
            ex.spin_once(timeout_sec=0.1)
            if bad_at is not None and time.time() >= bad_at:
                tell(f"clock {names[-1]} {10 * 365 * 86400}")
                t_clock = time.time() + 10.0
                while time.time() < t_clock:
                    ex.spin_once(timeout_sec=0.1)
                tell(f"clock {names[-1]} 0")
                time.sleep(3.0)
                tell(f"bad {names[-1]} 5")
                time.sleep(2.0)
                tell(f"stop {names[-1]}")
                bad_at = None
    finally:
        stop.set()
        stop_graph((cams, node), ex, listener, ctx)
    return {"t0": t0, "samples": samples, "results": results, "diags": diags, "node_rc": node.returncode}


def report(args: argparse.Namespace, run: dict) -> dict:
    samples = [(t, m) for t, m in run["samples"] if t - run["t0"] >= args.warmup]
    t = np.array([s[0] for s in samples])
    m = np.array([s[1] for s in samples])
    slope = float(np.polyfit((t - t[0]) / 3600.0, m, 1)[0]) if len(t) >= 3 else float("nan")
    span = (t[-1] - t[0]) if len(t) >= 2 else float("nan")
    diags = run["diags"]
    first, last = (diags[0][1], diags[-1][1]) if diags else ({}, {})
    dt = (diags[-1][0] - diags[0][0]) if len(diags) >= 2 else float("nan")
    counters = {
        k: int(v)
        for k, v in last.items()
        if k.startswith(("sync_drop_", "dropped_", "rejected_", "inference_errors"))
        and v.lstrip("-").isdigit()
    }
    sets = int(last.get("sets_processed", 0)) - int(first.get("sets_processed", 0))
    warn = sum(1 for _, d in diags if d.get("_level") not in ("0", None))
    out = {
        "minutes": args.minutes,
        "cameras": args.cameras,
        "rate_hz": args.rate,
        "rss_mb_first": float(m[0]) if len(m) else float("nan"),
        "rss_mb_last": float(m[-1]) if len(m) else float("nan"),
        "rss_mb_max": float(m.max()) if len(m) else float("nan"),
        "rss_slope_mb_per_hour": slope,
        "rss_span_s": span,
        "rss_samples": len(m),
        "results_per_s": len(run["results"]) / (60 * args.minutes),
        "sets_per_s": sets / dt if dt == dt and dt > 0 else float("nan"),
        "diagnostics": len(diags),
        "diagnostics_warn": warn,
        "drops": counters,
        "node_rc": run["node_rc"],
        "rss_mb_by_s": [(round(t - run["t0"], 1), round(v, 1)) for t, v in run["samples"]],
    }
    print(
        f"soak {args.minutes:g} min, {args.cameras} cameras at {args.rate:g} Hz "
        f"({args.size}); node rc {run['node_rc']}"
    )
    print(
        f"  RSS MB: first {out['rss_mb_first']:.0f}, last {out['rss_mb_last']:.0f}, max "
        f"{out['rss_mb_max']:.0f}; slope {slope:+.1f} MB/h over {span:.0f} s "
        f"({len(m)} samples after {args.warmup:g} s warm-up)"
    )
    print(
        f"  results {out['results_per_s']:.2f}/s; sets processed {out['sets_per_s']:.2f}/s "
        f"(node's count); diagnostics {len(diags)} ({warn} WARN)"
    )
    print(
        "  drops/rejections by reason: "
        + (", ".join(f"{k} {v}" for k, v in sorted(counters.items()) if v) or "none")
    )
    if diags:
        print(f"  last diagnostics: {diags[-1][1].get('_message', '')}")
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=2.0)
    p.add_argument("--cameras", type=int, default=3)
    p.add_argument("--rate", type=float, default=5.0)
    p.add_argument("--size", default="480x270")
    p.add_argument("--sample", type=float, default=2.0, help="seconds between RSS samples")
    p.add_argument("--warmup", type=float, default=30.0, help="seconds left out of the slope")
    p.add_argument(
        "--bad-camera-after",
        type=float,
        default=0.5,
        help="fraction of the run after which one camera turns bad (0 = never)",
    )
    p.add_argument("--domain", type=int, default=90 + os.getpid() % 100)
    p.add_argument("--json", default="", help="write the figures to this JSON file")
    p.add_argument("--device", default="cpu", help="unused: the node on its defaults")
    args = p.parse_args()
    from bench.machine import machine_info, machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)
    out = report(args, soak(args))
    if args.json:
        out = {**out, "machine": machine_info()} if isinstance(out, dict) else out
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

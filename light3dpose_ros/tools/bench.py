"""`light3dpose bench [NAME ...]`: run the benchmark scripts in `bench/` and print their tables.

Each `bench/bench_<name>.py` is a module that prints its numbers (`python -m bench.bench_<name>`
from the repository root); this command runs them one after another (all of them by default)
from a source checkout.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def available() -> list[str]:
    return sorted(p.stem[len("bench_") :] for p in BENCH_DIR.glob("bench_*.py"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "names",
        nargs="*",
        help=f"benchmarks to run (default: all of {', '.join(available()) or 'none found'})",
    )
    parser.add_argument("--device", default="cpu", help="passed to each benchmark")


def run(args: argparse.Namespace) -> int:
    names = args.names or available()
    if not BENCH_DIR.is_dir():
        print(f"bench/ not found at {BENCH_DIR}: benchmarks run from a source checkout", file=sys.stderr)
        return 2
    unknown = [n for n in names if n not in available()]
    if unknown:
        print(f"unknown benchmark(s) {unknown}; available: {available()}", file=sys.stderr)
        return 2
    status = 0
    for name in names:
        print(f"=== bench/{'bench_' + name}.py ===", flush=True)
        proc = subprocess.run(
            [sys.executable, "-m", f"bench.bench_{name}", "--device", args.device], cwd=BENCH_DIR.parent
        )
        status = status or proc.returncode
    return status


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m light3dpose_ros.tools.bench")
    add_arguments(parser)
    return run(parser.parse_args())


if __name__ == "__main__":
    sys.exit(main())

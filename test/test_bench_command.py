"""`light3dpose bench` finds the benchmarks of bench/ and passes each an option it takes."""

from __future__ import annotations

import ast
import subprocess
import sys

from conftest import REPO

from light3dpose_ros.tools import bench


def test_it_lists_the_benchmarks_of_the_checkout() -> None:
    assert bench.BENCH_DIR == REPO / "bench"
    assert bench.available() == sorted(
        p.stem.removeprefix("bench_") for p in (REPO / "bench").glob("bench_*.py")
    )
    assert "sync" in bench.available()


def test_every_benchmark_takes_the_device_option_it_is_given() -> None:
    for name in bench.available():
        tree = ast.parse((bench.BENCH_DIR / f"bench_{name}.py").read_text())
        options = {
            a.value
            for node in ast.walk(tree)
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument"
            for a in node.args[:1]
            if isinstance(a, ast.Constant)
        }
        assert "--device" in options, f"bench/bench_{name}.py has no --device option"


def test_a_benchmark_runs_as_a_module_of_the_checkout() -> None:
    """bench/ is a package: `python -m bench.bench_sync` imports its helpers without sys.path."""
    proc = subprocess.run(
        [sys.executable, "-m", "bench.bench_sync", "--cameras", "3", "--scenario", "healthy"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "ours, complete sets" in proc.stdout

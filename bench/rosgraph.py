"""What the ROS benchmarks share (bench_node.py, bench_soak.py): ending their process graph."""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Sequence
from typing import Any


def stop_graph(procs: Sequence[subprocess.Popen], executor: Any, listener: Any, context: Any) -> None:
    """SIGINT to the node and camera processes (a clean ROS shutdown), kill what has not ended
    after 20 s, then shut the listener's executor, node and context down."""
    for proc in procs:
        proc.send_signal(signal.SIGINT)
    for proc in procs:
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    executor.shutdown()
    listener.destroy_node()
    context.try_shutdown()

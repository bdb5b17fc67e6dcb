"""The stages of a node: latest-only worker threads, the job they pass on, their torch threads.

A stage is `Stage(name, work, setup)`; `NodeCore` runs each in its own `LatestWorker`, a thread
that keeps only the newest job waiting (older ones are dropped), so memory stays bounded and
the output never lags.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from ..sync import SyncSet

T = TypeVar("T")


@dataclass
class Job:
    """One synchronized set on its way through the stages."""

    sync_set: SyncSet
    last_in: float  # monotonic time the set's newest input arrived
    camera_updates: dict[str, Any] = field(default_factory=dict)  # name -> Camera, first stage
    data: Any = None  # what the previous stage produced
    people: int = 0  # results in the set (for /diagnostics)
    times: dict[str, float] = field(default_factory=dict)  # seconds per stage (/diagnostics)

    @property
    def stamp_ns(self) -> int:
        return self.sync_set.stamp_ns


@dataclass(frozen=True)
class Stage:
    """`work(job) -> job` (the job goes on), or None (it ends here: nothing to do or publish).
    `work` records its time in `job.times[name]` (seconds); it runs in the stage's own thread.
    `setup` runs once in that thread before the first job (e.g. torch's thread budget)."""

    name: str
    work: Callable[[Job], Job | None]
    setup: Callable[[], None] | None = None


class LatestWorker(Generic[T]):
    """A thread running `work(item)` on the newest item `put` (latest-only, a queue of one).

    `put` replaces an item still waiting (`on_drop()` is called for it); `min_interval` spaces
    the starts of two items (max_rate); an exception in `work` goes to `on_error(item, exc)`
    and the thread goes on. No lock is held while `work` runs.
    """

    def __init__(
        self,
        name: str,
        work: Callable[[T], None],
        on_error: Callable[[T, BaseException], None],
        on_drop: Callable[[], None],
        min_interval: float = 0.0,
        setup: Callable[[], None] | None = None,
    ) -> None:
        self.work, self.on_error, self.on_drop, self.setup = work, on_error, on_drop, setup
        self.min_interval = min_interval
        self._cond = threading.Condition()
        self._item: T | None = None
        self._has_item = False
        self._stop = False
        self._busy = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def put(self, item: T) -> None:
        with self._cond:
            if self._has_item:
                self.on_drop()
            self._item, self._has_item = item, True
            self._cond.notify()

    def idle(self) -> bool:
        """Nothing waiting and nothing running."""
        with self._cond:
            return not self._has_item and not self._busy

    def stop(self, timeout: float = 10.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    @property
    def stopped(self) -> bool:
        return self._stop

    def _loop(self) -> None:
        if self.setup is not None:
            self.setup()
        next_start = 0.0
        while True:
            with self._cond:
                while not self._stop and (not self._has_item or time.monotonic() < next_start):
                    wait = 0.2 if not self._has_item else next_start - time.monotonic()
                    self._cond.wait(max(wait, 0.0))
                if self._stop:
                    return
                item, self._item, self._has_item = self._item, None, False
                self._busy = True
            next_start = time.monotonic() + self.min_interval
            try:
                self.work(item)  # type: ignore[arg-type]
            except Exception as exc:  # never let one item take the thread down
                self.on_error(item, exc)  # type: ignore[arg-type]
            finally:
                with self._cond:
                    self._busy = False


# Thread budget of the pipelined node's two stages (bench/bench_pipeline.py, bench/bench_node.py
# --pipelined on,off; docs/architecture.md, docs/performance.md). The 2D stage is about 3/4 of a
# set's CPU time, so it may use every core, filling what the volumetric half leaves; the
# volumetric half gets a quarter of them (at least 1), so the two never ask for much more than
# the machine has. torch's intra-op count is per calling thread (OpenMP) and the backends follow
# it, so each stage sets its own in its thread (`torch_threads`).
def stage_threads(pipelined: bool, cores: int | None = None) -> tuple[int, int]:
    """(2D stage, volumetric half) torch threads; serial: both run on all cores."""
    import os

    cores = cores or len(os.sched_getaffinity(0))
    if not pipelined:
        return cores, cores
    return cores, max(1, cores // 4)


def torch_threads(n: int) -> Callable[[], None]:
    """A Stage.setup giving the stage's thread `n` torch intra-op threads (and so `n` threads to
    the backends, which follow torch's count in the calling thread)."""

    def setup() -> None:
        import torch

        # torch sets a thread's OpenMP count lazily, from the process-wide value last set, at its
        # first parallel call: make that happen now, or the other stage's setting wins later
        torch.get_num_threads()
        torch.set_num_threads(n)

    return setup


def estimate_stages(
    pipelined: bool, views: Callable[[Job], Job | None], fuse: Callable[[Job], Job | None]
) -> tuple[list[Stage], tuple[int, int]]:
    """The stages of images -> people and their torch threads (stage_threads): pipelined,
    `views` (the 2D stage) and `fuse` (the volumetric half) in two threads; else one stage
    `estimate` running both."""
    views_threads, fuse_threads = stage_threads(pipelined)
    if pipelined:
        return [
            Stage("views", views, torch_threads(views_threads)),
            Stage("fuse", fuse, torch_threads(fuse_threads)),
        ], (views_threads, fuse_threads)

    def estimate(job: Job) -> Job | None:
        out = views(job)
        return None if out is None else fuse(out)

    return [Stage("estimate", estimate, torch_threads(views_threads))], (views_threads, fuse_threads)

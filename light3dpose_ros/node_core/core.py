"""The nodes' ROS-free core: inputs -> synchronized sets -> latest-only stages -> results.

The three nodes (`ros/node.py`, `ros/view_node.py`, `ros/fusion_node.py`) are thin shells: each
declares its parameters, converts its messages, and wires one `NodeCore` with its stages and its
publish step. Everything else lives in this package and is tested without rclpy
(test/test_node_core.py):

- `NodeCore.add` (the synchronizer's input), `reject` (a counted, throttled bad input),
  `count`, `warn` (throttle.py), `camera_update` (delivered to the first stage before its next
  set);
- the stages (stages.py): `Stage(name, work)` run in order on one set, each in a latest-only
  thread (a job replaced while waiting is counted in `dropped_stale_sets`); with two stages the
  first works on the next set while the second finishes the current one (the pipelined node),
  and results still leave in stamp order (an older set reaching the last stage is dropped,
  unless the stamps jumped back by more than `RESTART_JUMP_S` or two sets in a row are older:
  a looping or restarted bag, a new run that is warned about and counted in `stamp_restarts`);
- `diagnostics()`: the values of the `/diagnostics` message (fps, latency, per-stage times,
  counters, synchronizer stats, silent cameras), counted per period; a warning while a camera
  is silent, the synchronizer drops everything of a camera, or inputs were rejected in the
  period (a CameraInfo refused keeps it WARN as long as it comes).

How to add to a node: a publisher is the node's own (create it in the node's `__init__`, publish
from its last stage's `work`, which runs in that stage's thread); a new warning is
`core.warn(key, message)` (throttled per key; also `core.count(name)` to count it in
/diagnostics) or `core.reject(topic, kind, reason)` for a dropped input message; a new
diagnostics value goes into `NodeCore.extra_values` (a callable returning a dict).
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from ..config import SyncConfig
from ..sync import ApproximateTimeSynchronizer, ClockWatch, SyncSet, usable_min_cameras
from .diagnostics import Diagnostics, Period
from .stages import Job, LatestWorker, Stage
from .throttle import WARN_INTERVAL, Warnings

RESTART_JUMP_S = 1.0
"""A set this many seconds older than the last result, or a second set in a row older than it,
is a new run (a bag looping, a player restarted: every stamp jumps back), not a late set: it is
processed, not dropped. A single set a little older (a partial set that expired after a newer
full one) is dropped, so results leave in stamp order. The tracker drops its tracks on such a
jump by its own rule."""

SILENT_S = 3.0  # a camera with no image for this long (and two periods) is silent


def _duration(seconds: float) -> str:
    """'40 ms' under a second (a jump of 0.04 s is no '0.0 s'), else '4.9 s'."""
    return f"{seconds * 1e3:.0f} ms" if seconds < 1.0 else f"{seconds:.1f} s"


class Logger(Protocol):
    """What the core logs through (an rclpy logger, or `logging.getLogger(...)`)."""

    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


class NodeCore:
    """Synchronizer + latest-only stages + counters + throttled warnings (module docstring).

    cameras: the stream names; queue_size, slop, min_cameras: the synchronizer's (min_cameras
    above the number of cameras is warned about and means all); stages: run in order, each in
    its own thread; warn_interval: seconds between two warnings of one key; max_rate: sets per
    second at most (0 = as fast as they come); stopping: a callable that says the process is
    shutting down (an error then is not reported).
    """

    def __init__(
        self,
        cameras: Sequence[str],
        stages: Sequence[Stage],
        log: Logger,
        *,
        queue_size: int = SyncConfig.queue_size,
        slop: float = SyncConfig.slop,
        min_cameras: int = SyncConfig.min_cameras,
        warn_interval: float = WARN_INTERVAL,
        max_rate: float = 0.0,
        stopping: Callable[[], bool] = lambda: False,
    ) -> None:
        if not stages:
            raise ValueError("NodeCore: at least one stage")
        self.cameras = list(cameras)
        self.log = log
        self.warn = Warnings(log.warning, warn_interval)
        self.stopping = stopping
        self.extra_values: Callable[[], dict[str, Any]] | None = None
        self._lock = threading.Lock()  # counters and the period stats
        self.counters: dict[str, int] = {}
        self._period = Period()
        self._people_last = 0
        self._last_input: dict[str, float] = {}
        self._rejects: dict[tuple[str, str], str] = {}  # (topic, kind) -> last reason
        self._prev_elapsed = 0.0  # length of the previous period
        self._said_once: set[tuple[str, str]] = set()
        self._camera_updates: dict[str, Any] = {}
        self._last_out: int | None = None  # stamp of the newest result
        self._behind = 0  # sets in a row older than it
        min_cameras = usable_min_cameras(min_cameras, len(self.cameras), log.warning)
        self.min_cameras = min_cameras or len(self.cameras)
        self.sync = ApproximateTimeSynchronizer(
            self.cameras, queue_size, slop, min_cameras, self._set_callback
        )
        self.clocks = ClockWatch()  # names a camera whose clock is off
        self._streams_before = self.sync.stream_stats()  # per-stream counts at the last report
        self._drops_before = 0
        self._sets_before = 0
        self.stages = list(stages)
        min_dt = 1.0 / max_rate if max_rate > 0 else 0.0
        self.workers = [
            LatestWorker(
                f"light3dpose-{s.name}",
                self._runner(i),
                self._on_error,
                lambda: self.count("dropped_stale_sets"),
                min_interval=min_dt if i == 0 else 0.0,
                setup=s.setup,
            )
            for i, s in enumerate(self.stages)
        ]

    def start(self) -> None:
        for w in self.workers:
            w.start()

    def close(self) -> None:
        """Stop the stage threads (a set in flight finishes its current stage)."""
        for w in self.workers:
            w.stop()

    # --- inputs (any thread) ------------------------------------------------------------------
    def add(
        self, name: str, stamp_ns: int, item: Any, received: float | None = None, counter: str = "images"
    ) -> None:
        """One converted input of camera `name` at `stamp_ns` (counted under `counter`)."""
        received = time.monotonic() if received is None else received
        self.count(counter)
        self._last_input[name] = received
        self.sync.add(name, stamp_ns, (item, received))
        for line in self.clocks.check(self.sync):
            self.log.warning(line)

    def reject(self, topic: str, kind: str, reason: str) -> None:
        """Count a rejected input (`rejected_<kind>`) and warn, throttled per (topic, kind); an
        unsupported encoding is warned once per topic and encoding (it will not change)."""
        self.count(f"rejected_{kind}")
        with self._lock:
            self._rejects[(topic, kind)] = reason
            if kind == "encoding":
                if (topic, reason) in self._said_once:
                    return
                self._said_once.add((topic, reason))
        if kind == "encoding":
            self.log.warning(
                f"{topic}: dropped a message: {reason} (said once per topic and "
                "encoding; all are counted in rejected_encoding)"
            )
            return
        self.warn((topic, kind), f"{topic}: dropped a message: {reason}")

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counters[key] = self.counters.get(key, 0) + n

    def camera_update(self, name: str, camera: Any) -> None:
        """New intrinsics of `name`: handed to the first stage with its next set."""
        with self._lock:
            self._camera_updates[name] = camera

    def flush(self, timeout: float = 30.0) -> bool:
        """Wait until every stage is idle (tests, end of input); True if they all are."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(w.idle() for w in self.workers):
                return True
            time.sleep(0.01)
        return False

    # --- the stages ---------------------------------------------------------------------------
    def _set_callback(self, sync_set: SyncSet) -> None:
        last_in = max(received for _, received in sync_set.items.values())
        self.workers[0].put(Job(sync_set, last_in))

    def _runner(self, i: int) -> Callable[[Job], None]:
        stage, last = self.stages[i], i == len(self.stages) - 1

        def run(job: Job) -> None:
            if i == 0:
                with self._lock:
                    job.camera_updates, self._camera_updates = self._camera_updates, {}
            if last and self._last_out is not None and job.stamp_ns <= self._last_out:
                back = (self._last_out - job.stamp_ns) * 1e-9
                self._behind += 1
                if back <= RESTART_JUMP_S and self._behind < 2:
                    self.count("dropped_out_of_order_sets")  # results leave in stamp order
                    return
                self._behind = 0
                self.count("stamp_restarts")
                self.warn(
                    ("stamps", "restart"),
                    f"stamps jumped back by {_duration(back)} (a "
                    "bag looping or restarted?): a new run starts at this set",
                )
            elif last:
                self._behind = 0
            out = stage.work(job)
            if out is None:
                return
            if last:
                self._last_out = out.stamp_ns
                self._record(out)
            else:
                self.workers[i + 1].put(out)

        return run

    def _on_error(self, job: Job, exc: BaseException) -> None:
        if self.stopping() or any(w.stopped for w in self.workers):
            return
        self.count("inference_errors")
        self.warn(
            ("worker", type(exc).__name__),
            f"processing the set at {job.stamp_ns} failed: {exc}\n{traceback.format_exc()}",
        )

    def _record(self, job: Job) -> None:
        """Account one finished set (latency from its newest input's arrival)."""
        latency = time.monotonic() - job.last_in
        with self._lock:
            p = self._period
            p.sets += 1
            p.latency_sum += latency
            p.latency_max = max(p.latency_max, latency)
            p.infer_sum += sum(job.times.values())
            for k, v in job.times.items():
                p.stage_sum[k] = p.stage_sum.get(k, 0.0) + v
            self._people_last = job.people
            self.counters["sets_processed"] = self.counters.get("sets_processed", 0) + 1
            if job.sync_set.missing:
                self.counters["partial_sets_processed"] = self.counters.get("partial_sets_processed", 0) + 1

    # --- diagnostics --------------------------------------------------------------------------
    def diagnostics(self, now: float | None = None) -> Diagnostics:
        """The values since the last call (a new period starts)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            period, self._period = self._period, Period(start=now)
            values: dict[str, Any] = dict(self.counters)
            rejects, self._rejects = self._rejects, {}
        elapsed = max(now - period.start, 1e-9)
        n = period.sets
        fps = n / elapsed
        latency = 1e3 * period.latency_sum / n if n else 0.0
        # silent: nothing in this period and the one before (and SILENT_S): an executor starved
        # under load runs the subscriptions in bursts, which is no camera's silence
        quiet = max(elapsed + self._prev_elapsed, SILENT_S)
        self._prev_elapsed = elapsed
        silent = sorted(c for c in self.cameras if now - self._last_input.get(c, -1e9) > quiet)
        values.update(
            {
                "fps": f"{fps:.2f}",
                "latency_ms_mean": f"{latency:.1f}",
                "latency_ms_max": f"{1e3 * period.latency_max:.1f}",
                "inference_ms_mean": f"{1e3 * period.infer_sum / n:.1f}" if n else "0.0",
            }
        )
        values.update({f"{k}_ms_mean": f"{1e3 * v / n:.1f}" for k, v in period.stage_sum.items()})
        values.update({"people": self._people_last, "silent_cameras": ",".join(silent)})
        values.update({f"sync_{k}": v for k, v in self.sync.stats().items()})
        if self.extra_values is not None:
            values.update(self.extra_values())
        message = f"{fps:.1f} fps, {latency:.0f} ms latency" + (
            f"; no images from {', '.join(silent)}" if silent else ""
        )
        problems = self._sync_problems() + [
            f"{topic}: rejecting {kind.replace('_', ' ')} messages ({reason})"[:300]
            for (topic, kind), reason in sorted(rejects.items())
        ]
        if problems:
            message += "; " + "; ".join(problems)
        return Diagnostics({k: str(v) for k, v in values.items()}, bool(silent or problems), message)

    def _sync_problems(self) -> list[str]:
        """Since the last report: cameras whose images all were dropped by the synchronizer
        (warned, throttled per camera), and drops while no set came out."""
        streams, stats = self.sync.stream_stats(), self.sync.stats()
        offsets = self.sync.clock_offsets()
        problems = []
        for cam, now in streams.items():
            before = self._streams_before.get(cam, {"received": 0, "used": 0})
            received = now["received"] - before["received"]
            if received >= 3 and now["used"] == before["used"]:
                text = (
                    f"none of {received} images of camera {cam} joined a set (its stamps "
                    f"are {offsets.get(cam, 0) / 1e9:+.3f} s off the rig's)"
                )
                problems.append(text)
                self.warn(("never_in_set", cam), text)
        drops = sum(v for k, v in stats.items() if k.startswith("drop_"))
        if drops > self._drops_before and stats["sets"] + stats["partial_sets"] == self._sets_before:
            problems.append(
                f"no set while {drops - self._drops_before} messages were dropped by the synchronizer"
            )
        self._streams_before, self._drops_before = streams, drops
        self._sets_before = stats["sets"] + stats["partial_sets"]
        return problems

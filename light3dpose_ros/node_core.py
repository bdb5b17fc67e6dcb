"""The nodes' ROS-free core: inputs -> synchronized sets -> latest-only stages -> results.

The three nodes (`ros/node.py`, `ros/view_node.py`, `ros/fusion_node.py`) are thin shells: each
declares its parameters, converts its messages, and wires one `NodeCore` with its stages and its
publish step. Everything else lives here and is tested without rclpy (test/test_node_core.py):

- `Throttle` / `Warnings`: a kind of warning at most once per interval per key, with a count of
  what was held back (the nodes and `bags/replay.py`);
- `NodeCore.add` (the synchronizer's input), `reject` (a counted, throttled bad input),
  `count`, `warn`, `camera_update` (delivered to the first stage before its next set);
- the stages: `Stage(name, work)` run in order on one set; each stage is a `LatestWorker`
  thread that keeps only the newest job waiting (older ones are dropped and counted in
  `dropped_stale_sets`), so memory stays bounded and the output never lags; with two stages the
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
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Generic, Protocol, Sequence, TypeVar

from .sync import ApproximateTimeSynchronizer, ClockWatch, SyncSet

T = TypeVar("T")

RESTART_JUMP_S = 1.0
"""A set this many seconds older than the last result, or a second set in a row older than it,
is a new run (a bag looping, a player restarted: every stamp jumps back), not a late set: it is
processed, not dropped. A single set a little older (a partial set that expired after a newer
full one) is dropped, so results leave in stamp order. The tracker drops its tracks on such a
jump by its own rule."""

WARN_INTERVAL = 5.0         # seconds between two warnings of one kind (nodes' default, replay)
SILENT_S = 3.0              # a camera with no image for this long (and two periods) is silent


def _duration(seconds: float) -> str:
    """'40 ms' under a second (a jump of 0.04 s is no '0.0 s'), else '4.9 s'."""
    return f"{seconds * 1e3:.0f} ms" if seconds < 1.0 else f"{seconds:.1f} s"


class Logger(Protocol):
    """What the core logs through (an rclpy logger, or `logging.getLogger(...)`)."""

    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


class Throttle:
    """At most one warning per key per `interval` seconds; counts what it held back."""

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval, self.clock = interval, clock
        self._last: dict[Any, float] = {}
        self._held: dict[Any, int] = {}
        self._lock = threading.Lock()

    def __call__(self, key: Any) -> int | None:
        """None = stay quiet; else the number of occurrences held back since the last warning."""
        now = self.clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self.interval:
                self._held[key] = self._held.get(key, 0) + 1
                return None
            self._last[key] = now
            return self._held.pop(key, 0)


class Warnings:
    """`warn(key, message)`: the message through `log`, throttled per key (see Throttle)."""

    def __init__(self, log: Callable[[str], Any], interval: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.log, self.throttle = log, Throttle(interval, clock)

    def __call__(self, key: Any, message: str) -> bool:
        """True if the message went out (`(N more since the last warning)` appended)."""
        held = self.throttle(key)
        if held is None:
            return False
        self.log(message + (f" ({held} more since the last warning)" if held else ""))
        return True


@dataclass
class Job:
    """One synchronized set on its way through the stages."""

    sync_set: SyncSet
    last_in: float                          # monotonic time the set's newest input arrived
    camera_updates: dict[str, Any] = field(default_factory=dict)  # name -> Camera, first stage
    data: Any = None                        # what the previous stage produced
    people: int = 0                         # results in the set (for /diagnostics)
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

    def __init__(self, name: str, work: Callable[[T], None],
                 on_error: Callable[[T, BaseException], None], on_drop: Callable[[], None],
                 min_interval: float = 0.0, setup: Callable[[], None] | None = None) -> None:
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


@dataclass
class _Period:
    """What happened since the last diagnostics message."""

    sets: int = 0
    latency_sum: float = 0.0
    latency_max: float = 0.0
    infer_sum: float = 0.0
    stage_sum: dict[str, float] = field(default_factory=dict)
    start: float = field(default_factory=time.monotonic)


@dataclass(frozen=True)
class Diagnostics:
    """The values of one /diagnostics status, and whether it is a warning."""

    values: dict[str, str]
    warn: bool
    message: str


class NodeCore:
    """Synchronizer + latest-only stages + counters + throttled warnings (module docstring).

    cameras: the stream names; queue_size, slop, min_cameras: the synchronizer's (min_cameras
    above the number of cameras is warned about and means all); stages: run in order, each in
    its own thread; warn_interval: seconds between two warnings of one key; max_rate: sets per
    second at most (0 = as fast as they come); stopping: a callable that says the process is
    shutting down (an error then is not reported).
    """

    def __init__(self, cameras: Sequence[str], stages: Sequence[Stage], log: Logger, *,
                 queue_size: int = 10, slop: float = 0.05, min_cameras: int = 0,
                 warn_interval: float = 5.0, max_rate: float = 0.0,
                 stopping: Callable[[], bool] = lambda: False) -> None:
        if not stages:
            raise ValueError("NodeCore: at least one stage")
        self.cameras = list(cameras)
        self.log = log
        self.warn = Warnings(log.warning, warn_interval)
        self.stopping = stopping
        self.extra_values: Callable[[], dict[str, Any]] | None = None
        self._lock = threading.Lock()                      # counters and the period stats
        self.counters: dict[str, int] = {}
        self._period = _Period()
        self._people_last = 0
        self._last_input: dict[str, float] = {}
        self._rejects: dict[tuple[str, str], str] = {}     # (topic, kind) -> last reason
        self._prev_elapsed = 0.0                           # length of the previous period
        self._said_once: set[tuple[str, str]] = set()
        self._camera_updates: dict[str, Any] = {}
        self._last_out: int | None = None                  # stamp of the newest result
        self._behind = 0                                   # sets in a row older than it
        if min_cameras > len(self.cameras):
            log.warning(f"min_cameras {min_cameras} > {len(self.cameras)} usable cameras: "
                        "using all")
            min_cameras = 0
        self.min_cameras = min_cameras or len(self.cameras)
        self.sync = ApproximateTimeSynchronizer(self.cameras, queue_size, slop, min_cameras,
                                                self._set_callback)
        self.clocks = ClockWatch()                         # names a camera whose clock is off
        self._streams_before = self.sync.stream_stats()    # per-stream counts at the last report
        self._drops_before = 0
        self._sets_before = 0
        self.stages = list(stages)
        min_dt = 1.0 / max_rate if max_rate > 0 else 0.0
        self.workers = [
            LatestWorker(f"light3dpose-{s.name}", self._runner(i), self._on_error,
                         lambda: self.count("dropped_stale_sets"),
                         min_interval=min_dt if i == 0 else 0.0, setup=s.setup)
            for i, s in enumerate(self.stages)]

    def start(self) -> None:
        for w in self.workers:
            w.start()

    def close(self) -> None:
        """Stop the stage threads (a set in flight finishes its current stage)."""
        for w in self.workers:
            w.stop()

    # --- inputs (any thread) ------------------------------------------------------------------
    def add(self, name: str, stamp_ns: int, item: Any, received: float | None = None,
            counter: str = "images") -> None:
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
            self.log.warning(f"{topic}: dropped a message: {reason} (said once per topic and "
                             "encoding; all are counted in rejected_encoding)")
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
                    self.count("dropped_out_of_order_sets")   # results leave in stamp order
                    return
                self._behind = 0
                self.count("stamp_restarts")
                self.warn(("stamps", "restart"), f"stamps jumped back by {_duration(back)} (a "
                          "bag looping or restarted?): a new run starts at this set")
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
        self.warn(("worker", type(exc).__name__),
                  f"processing the set at {job.stamp_ns} failed: {exc}\n{traceback.format_exc()}")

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
                self.counters["partial_sets_processed"] = \
                    self.counters.get("partial_sets_processed", 0) + 1

    # --- diagnostics --------------------------------------------------------------------------
    def diagnostics(self, now: float | None = None) -> Diagnostics:
        """The values since the last call (a new period starts)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            period, self._period = self._period, _Period(start=now)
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
        values.update({
            "fps": f"{fps:.2f}", "latency_ms_mean": f"{latency:.1f}",
            "latency_ms_max": f"{1e3 * period.latency_max:.1f}",
            "inference_ms_mean": f"{1e3 * period.infer_sum / n:.1f}" if n else "0.0"})
        values.update({f"{k}_ms_mean": f"{1e3 * v / n:.1f}" for k, v in period.stage_sum.items()})
        values.update({"people": self._people_last, "silent_cameras": ",".join(silent)})
        values.update({f"sync_{k}": v for k, v in self.sync.stats().items()})
        if self.extra_values is not None:
            values.update(self.extra_values())
        message = f"{fps:.1f} fps, {latency:.0f} ms latency" + (
            f"; no images from {', '.join(silent)}" if silent else "")
        problems = self._sync_problems() + [
            f"{topic}: rejecting {kind.replace('_', ' ')} messages ({reason})"[:300]
            for (topic, kind), reason in sorted(rejects.items())]
        if problems:
            message += "; " + "; ".join(problems)
        return Diagnostics({k: str(v) for k, v in values.items()}, bool(silent or problems),
                           message)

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
                text = (f"none of {received} images of camera {cam} joined a set (its stamps "
                        f"are {offsets.get(cam, 0) / 1e9:+.3f} s off the rig's)")
                problems.append(text)
                self.warn(("never_in_set", cam), text)
        drops = sum(v for k, v in stats.items() if k.startswith("drop_"))
        if drops > self._drops_before and stats["sets"] + stats["partial_sets"] == \
                self._sets_before:
            problems.append(f"no set while {drops - self._drops_before} messages were dropped "
                            "by the synchronizer")
        self._streams_before, self._drops_before = streams, drops
        self._sets_before = stats["sets"] + stats["partial_sets"]
        return problems


class TrackerTimeout:
    """track_timeout 0 (auto): keep the tracker's timeout above 3x the stamp gap between
    processed sets (a slow CPU processes one set in several), so that tracks survive from one
    result to the next and can be confirmed. Gives the tracker its own config copy (the
    Estimator's config is not written). `fixed`: a timeout given by the user, left alone."""

    def __init__(self, tracker: Any, fixed: bool, log: Callable[[str], Any]) -> None:
        self.tracker, self.fixed, self.log = tracker, fixed, log
        self.base = tracker.cfg.max_missed_seconds if tracker is not None else 0.0
        self.last: int | None = None      # stamp of the last processed set
        self.gap: float | None = None     # smoothed stamp gap between processed sets

    def update(self, stamp_ns: int) -> None:
        """Before the tracker sees the set at `stamp_ns`."""
        last, self.last = self.last, stamp_ns
        tracker = self.tracker
        if tracker is None or self.fixed or last is None or stamp_ns <= last:
            return
        gap = (stamp_ns - last) * 1e-9
        self.gap = gap if self.gap is None else 0.8 * self.gap + 0.2 * gap
        timeout = max(self.base, 3.0 * self.gap)
        if timeout > 1.2 * tracker.cfg.max_missed_seconds:
            self.log(f"results come every {self.gap:.2f} s: tracker timeout raised to "
                     f"{timeout:.1f} s (parameter track_timeout fixes it)")
        tracker.cfg = replace(tracker.cfg, max_missed_seconds=timeout)


# Thread budget of the pipelined node's two stages (bench/bench_pipeline.py, bench/bench_node.py
# --pipelined on,off; docs/architecture.md). The 2D stage is ~3/4 of the CPU time of a set (4
# views: ~290 of ~380 CPU ms), so it may use every core, filling what the volumetric half leaves;
# the volumetric half gets a quarter of them (1 of 2), so the two never ask for much more than
# the machine has. torch's intra-op count is per calling thread (OpenMP) and the backends follow
# it, so each stage sets its own in its thread (`torch_threads`).
def stage_threads(pipelined: bool, cores: int | None = None) -> tuple[int, int]:
    """(2D stage, volumetric half) torch threads; serial: both run on all cores."""
    import os
    cores = cores or len(os.sched_getaffinity(0))
    if not pipelined:
        return cores, cores
    return cores, max(1, cores // 4)


def estimate_stages(pipelined: bool, views: Callable[[Job], Job | None],
                    fuse: Callable[[Job], Job | None]) -> tuple[list[Stage], tuple[int, int]]:
    """The stages of images -> people and their torch threads (stage_threads): pipelined,
    `views` (the 2D stage) and `fuse` (the volumetric half) in two threads; else one stage
    `estimate` running both."""
    views_threads, fuse_threads = stage_threads(pipelined)
    if pipelined:
        return [Stage("views", views, torch_threads(views_threads)),
                Stage("fuse", fuse, torch_threads(fuse_threads))], (views_threads, fuse_threads)

    def estimate(job: Job) -> Job | None:
        out = views(job)
        return None if out is None else fuse(out)
    return [Stage("estimate", estimate, torch_threads(views_threads))], (views_threads,
                                                                          fuse_threads)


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

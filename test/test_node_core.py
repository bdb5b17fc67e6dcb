"""The nodes' ROS-free core: latest-only stages, stamp order, counters, throttled warnings,
diagnostics, the tracker timeout, parameters through the config loader (no rclpy here)."""

from __future__ import annotations

import threading
import time

import pytest

from light3dpose_ros.config import ConfigError, TrackerConfig
from light3dpose_ros.node_core.core import NodeCore
from light3dpose_ros.node_core.stages import Job, LatestWorker, Stage
from light3dpose_ros.node_core.throttle import Throttle, Warnings
from light3dpose_ros.node_core.tracker_timeout import TrackerTimeout


class Log:
    """Collects what the core logs (the nodes pass their rclpy logger)."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(("info", message))

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))

    def error(self, message: str) -> None:
        self.lines.append(("error", message))

    def of(self, level: str) -> list[str]:
        return [m for lv, m in self.lines if lv == level]


def test_throttle_holds_back_and_counts_per_key() -> None:
    now = [0.0]
    throttle = Throttle(5.0, clock=lambda: now[0])
    assert throttle("a") == 0 and throttle("a") is None and throttle("b") == 0
    now[0] = 4.9
    assert throttle("a") is None
    now[0] = 5.1
    assert throttle("a") == 2
    out: list[str] = []
    warn = Warnings(out.append, 5.0, clock=lambda: now[0])
    assert warn("k", "first") and not warn("k", "second")
    now[0] = 11.0
    assert warn("k", "third") and out == ["first", "third (1 more since the last warning)"]


def test_latest_worker_keeps_only_the_newest_item_and_survives_errors() -> None:
    gate, started, seen, errors, drops = threading.Event(), threading.Event(), [], [], []

    def work(item: int) -> None:
        if item == 0:
            started.set()
            gate.wait(10)
        if item == 3:
            raise RuntimeError("boom")
        seen.append(item)

    worker = LatestWorker(
        "t", work, lambda item, exc: errors.append((item, str(exc))), lambda: drops.append(1)
    )
    worker.start()
    worker.put(0)
    assert started.wait(10)
    for i in (1, 2, 3):  # 0 runs; 1 and 2 are replaced while waiting, 3 stays
        worker.put(i)
    gate.set()
    end = time.monotonic() + 10
    while not (worker.idle() and errors) and time.monotonic() < end:
        time.sleep(0.005)
    worker.put(4)
    while not (worker.idle() and 4 in seen) and time.monotonic() < end:
        time.sleep(0.005)
    worker.stop()
    assert seen == [0, 4] and errors == [(3, "boom")] and len(drops) == 2


def _core(stages: list[Stage], log: Log, **kw) -> NodeCore:
    return NodeCore(["a", "b"], stages, log, slop=0.01, **kw)


def _feed(core: NodeCore, stamps: list[int]) -> None:
    for s in stamps:
        core.add("a", s, f"a{s}")
        core.add("b", s + 1000, f"b{s}")


def test_two_stages_overlap_and_results_leave_in_stamp_order() -> None:
    """While the second stage works on set k, the first works on set k+1; the second stage
    never sees sets out of stamp order, and both stages' times reach the diagnostics."""
    log, order, active, overlap = Log(), [], set(), []
    lock = threading.Lock()

    def stage(name: str, seconds: float):
        def work(job: Job) -> Job:
            with lock:
                active.add(name)
                if len(active) == 2:
                    overlap.append(job.stamp_ns)
            time.sleep(seconds)
            with lock:
                active.discard(name)
            job.times[name] = seconds
            if name == "fuse":
                order.append(job.stamp_ns)
                job.people = 2
            return job

        return work

    core = _core([Stage("views", stage("views", 0.05)), Stage("fuse", stage("fuse", 0.05))], log)
    core.start()
    try:
        for k in range(8):
            _feed(core, [k * 100_000_000])
            time.sleep(0.06)
        assert core.flush(10)
    finally:
        core.close()
    assert order == sorted(order) and len(order) >= 4, order
    assert overlap, "the two stages never ran at the same time"
    d = core.diagnostics()
    assert d.values["sets_processed"] == str(len(order)) and d.values["people"] == "2"
    assert float(d.values["views_ms_mean"]) == pytest.approx(50.0)
    assert float(d.values["fuse_ms_mean"]) == pytest.approx(50.0)
    assert float(d.values["inference_ms_mean"]) == pytest.approx(100.0)
    assert d.values["images"] == "16" and d.values["sync_sets"] == "8"


def test_a_busy_stage_drops_stale_sets_and_an_older_set_never_follows_a_newer() -> None:
    log, done = Log(), []
    gate = threading.Event()

    def slow(job: Job) -> Job:
        gate.wait(10)
        done.append(job.stamp_ns)
        return job

    core = _core([Stage("only", slow)], log)
    core.start()
    try:
        _feed(core, [100_000_000])  # runs, blocked on the gate
        time.sleep(0.05)
        _feed(core, [200_000_000, 300_000_000, 400_000_000])  # 2 of them replaced
        gate.set()
        assert core.flush(10)
        _feed(core, [50_000_000])  # older than what went out: dropped
        assert core.flush(10)
    finally:
        core.close()
    values = core.diagnostics().values
    assert done == [100_001_000, 400_001_000]  # a set's stamp: its newest
    assert values["dropped_stale_sets"] == "2" and values["dropped_out_of_order_sets"] == "1"


def test_stamps_jumping_back_by_seconds_start_a_new_run() -> None:
    """A looping bag: every stamp jumps back by more than RESTART_JUMP_S. Those sets are a new
    run (processed, warned about once, counted), unlike a set a little older than the last."""
    log, done = Log(), []

    def only(job: Job) -> Job:
        done.append(job.stamp_ns)
        return job

    core = _core([Stage("only", only)], log)
    core.start()
    try:
        for s in (5_000_000_000, 5_100_000_000, 200_000_000, 300_000_000, 250_000_000):
            _feed(core, [s])
            assert core.flush(10)
    finally:
        core.close()
    values = core.diagnostics().values
    assert done == [5_000_001_000, 5_100_001_000, 200_001_000, 300_001_000]
    assert values["stamp_restarts"] == "1" and values["dropped_out_of_order_sets"] == "1"
    assert sum("jumped back by 4.9 s" in m for _, m in log.lines) == 1


def test_a_short_bag_looping_restarts_on_the_second_older_set() -> None:
    """A 1 s bag played with --loop jumps back by less than RESTART_JUMP_S: its first older set
    is dropped like a late one, the second in a row starts the new run."""
    log, done = Log(), []

    def only(job: Job) -> Job:
        done.append(job.stamp_ns // 1_000_000)
        return job

    core = _core([Stage("only", only)], log)
    core.start()
    try:
        for ms in (1000, 1200, 1400, 1600, 1800, 1000, 1200, 1400, 1300, 1600):
            _feed(core, [ms * 1_000_000])
            assert core.flush(10)
    finally:
        core.close()
    values = core.diagnostics().values
    assert done == [1000, 1200, 1400, 1600, 1800, 1200, 1400, 1600]
    assert values["stamp_restarts"] == "1" and values["dropped_out_of_order_sets"] == "2"


def test_rejects_errors_and_camera_updates() -> None:
    log, updates = Log(), []

    def work(job: Job) -> Job:
        updates.append(dict(job.camera_updates))
        if job.stamp_ns == 200_001_000:
            raise ValueError("bad set")
        return job

    core = _core([Stage("only", work)], log, warn_interval=60.0, min_cameras=3)
    assert log.of("warning") == ["min_cameras 3 > 2 usable cameras: using all"]
    core.start()
    try:
        core.reject("/cam/image_raw", "encoding", "unsupported encoding '32FC1'")
        core.reject("/cam/image_raw", "encoding", "unsupported encoding '32FC1'")
        core.camera_update("a", "new intrinsics")
        _feed(core, [100_000_000])
        assert core.flush(10)
        _feed(core, [200_000_000])
        assert core.flush(10)
    finally:
        core.close()
    assert updates == [{"a": "new intrinsics"}, {}]  # delivered once, to the next set
    values = core.diagnostics().values
    assert values["rejected_encoding"] == "2" and values["inference_errors"] == "1"
    warnings = log.of("warning")
    assert sum("/cam/image_raw: dropped a message: unsupported encoding" in w for w in warnings) == 1
    assert any("processing the set at 200001000 failed: bad set" in w for w in warnings)


def test_diagnostics_name_silent_cameras_and_reset_the_period() -> None:
    core = _core([Stage("only", lambda job: job)], Log())
    core.add("a", 1, "x")
    now = time.monotonic()
    d = core.diagnostics(now)
    assert d.warn and d.values["silent_cameras"] == "b" and "no images from b" in d.message
    d = core.diagnostics(now + 5.0)
    assert d.values["fps"] == "0.00"
    assert d.values["latency_ms_mean"] == "0.0" and d.values["images"] == "1"
    d = core.diagnostics(now + 20.0)  # nothing from a in this period and the one before
    assert d.values["silent_cameras"] == "a,b"


def test_a_camera_is_not_silent_for_a_burst_gap_under_load() -> None:
    """Under load the executor runs image callbacks in bursts; a gap of 1.5 s between two
    bursts, with reports every second, is no silence (no "no images from" any camera while
    results flow). Three seconds of nothing is."""
    core = _core([Stage("only", lambda job: job)], Log())
    t0 = time.monotonic()
    core.add("a", 1, "x", received=t0)
    core.add("b", 1, "x", received=t0)
    assert not core.diagnostics(t0 + 1.0).values["silent_cameras"]
    assert not core.diagnostics(t0 + 1.5).values["silent_cameras"]
    assert core.diagnostics(t0 + 3.5).values["silent_cameras"] == "a,b"


def test_jumps_under_a_second_are_said_in_ms_and_encodings_once() -> None:
    """'stamps jumped back by 0.0 s' said nothing: under a second the jump is in ms. An
    unsupported encoding is warned once per topic and encoding, however long it goes on."""
    log = Log()
    core = _core([Stage("only", lambda job: job)], log, warn_interval=0.0)
    core.start()
    try:
        for s in (5_000_000_000, 5_100_000_000, 5_060_000_000, 5_040_000_000):
            _feed(core, [s])
            assert core.flush(10)
    finally:
        core.close()
    assert sum("jumped back by 60 ms" in m for _, m in log.lines) == 1, log.lines
    for _ in range(5):
        core.reject("/cam/image_raw", "encoding", "unsupported encoding '32FC1'")
    core.reject("/cam/image_raw", "encoding", "unsupported encoding 'nonsense'")
    said = [m for m in log.of("warning") if "unsupported encoding" in m]
    assert len(said) == 2 and "'32FC1'" in said[0] and "'nonsense'" in said[1]
    assert core.diagnostics().values["rejected_encoding"] == "6"


def test_diagnostics_stay_warn_while_camera_info_is_rejected() -> None:
    """/diagnostics stays WARN while every CameraInfo is refused: a period with rejected inputs
    is a warning naming the topic and the reason; a clean one is OK."""
    core = _core([Stage("only", lambda job: job)], Log())
    t0 = time.monotonic()
    for k in range(3):
        core.add("a", k, "x", received=t0 + k)
        core.add("b", k, "x", received=t0 + k)
        core.reject("/a/camera_info", "camera_info", "CameraInfo: K is (nearly) singular")
        d = core.diagnostics(t0 + k + 0.5)
        assert d.warn and "/a/camera_info: rejecting camera info messages" in d.message
        assert "singular" in d.message
    core.add("a", 9, "x", received=t0 + 3)
    core.add("b", 9, "x", received=t0 + 3)
    assert not core.diagnostics(t0 + 3.5).warn


def test_tracker_timeout_follows_the_gap_on_a_copy_of_the_config() -> None:
    from light3dpose_ros.tracker import Tracker

    shared = TrackerConfig()
    tracker = Tracker(shared)
    lines: list[str] = []
    auto = TrackerTimeout(tracker, fixed=False, log=lines.append)
    for k in range(5):
        auto.update(k * 2_000_000_000)  # a result every 2 s
    assert tracker.cfg.max_missed_seconds == pytest.approx(6.0)
    assert shared.max_missed_seconds == 1.0 and tracker.cfg is not shared
    assert lines and "tracker timeout raised" in lines[0]
    fixed = Tracker(TrackerConfig(max_missed_seconds=0.5))
    keep = TrackerTimeout(fixed, fixed=True, log=lines.append)
    for k in range(3):
        keep.update(k * 2_000_000_000)
    assert fixed.cfg.max_missed_seconds == 0.5


def test_node_parameters_go_through_the_config_loader() -> None:
    """params.settings (no rclpy): types and ranges by config.from_dict, lists parsed."""
    from light3dpose_ros.ros.params import FuseSettings, InputSettings, declarations, settings

    base = {k: d for k, (d, _) in declarations(InputSettings).items()}
    s = settings(InputSettings, dict(base, cameras="00_03, 00_06", queue_size=3))
    assert s.cameras == ["00_03", "00_06"] and s.queue_size == 3
    assert settings(InputSettings, dict(base, cameras=[3, 6])).cameras == ["3", "6"]
    with pytest.raises(ConfigError, match=r"key 'queue_size': expected int, got 2\.5"):
        settings(InputSettings, dict(base, queue_size=2.5))
    with pytest.raises(ConfigError, match="key 'queue_size': expected >= 1, got 0"):
        settings(InputSettings, dict(base, queue_size=0))
    with pytest.raises(ConfigError, match="unknown key"):
        settings(InputSettings, dict(base, not_a_parameter=1))
    fuse = {k: d for k, (d, _) in declarations(FuseSettings).items()}
    assert settings(FuseSettings, dict(fuse, space_size="1, 2, 3")).space_size == [1.0, 2.0, 3.0]
    with pytest.raises(ConfigError, match="key 'refine': expected bool, got 'yes'"):
        settings(FuseSettings, dict(fuse, refine="yes"))


def test_each_stage_thread_keeps_its_own_torch_thread_count() -> None:
    """torch.set_num_threads is per OpenMP thread but lazily re-read from the process-wide value:
    a stage's count must survive the other stage setting another one afterwards."""
    import torch

    from light3dpose_ros.node_core.stages import torch_threads

    seen: dict[str, int] = {}
    first_set, second_set = threading.Event(), threading.Event()

    def a() -> None:
        torch_threads(2)()
        first_set.set()
        second_set.wait(10)
        seen["a"] = torch.get_num_threads()

    def b() -> None:
        first_set.wait(10)
        torch_threads(1)()
        second_set.set()
        seen["b"] = torch.get_num_threads()

    threads = [threading.Thread(target=f) for f in (a, b)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(10)
    assert seen == {"a": 2, "b": 1}

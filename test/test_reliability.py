"""Hostile input: one bad camera clock must cost only its own frames (synchronizer and replay)."""

from __future__ import annotations

from pathlib import Path

import pytest

from light3dpose_ros.bags.make_bag import BagOptions, make_bag
from light3dpose_ros.bags.msgtypes import IMAGE_TYPES, deserialize, serialize, time_msg
from light3dpose_ros.bags.reader import BagReader
from light3dpose_ros.bags.replay import ReplayOptions, replay
from light3dpose_ros.bags.writer import BagWriter
from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.config import Config
from light3dpose_ros.msgs.stamps import stamp_to_ns
from light3dpose_ros.sync import ApproximateTimeSynchronizer

S = 1_000_000_000
YEARS = 12 * 365 * 86400 * S  # a clock 12 years ahead (2038 for a 2026 rig)
CAMS = ["00_03", "00_06", "00_12", "00_13", "00_23"]


@pytest.mark.parametrize("offset", [YEARS, -YEARS, 3 * S])
@pytest.mark.parametrize("min_cameras", [4, 0])
def test_one_camera_off_by_years_costs_only_its_own_frames(min_cameras: int, offset: int) -> None:
    """The last of 5 cameras is `offset` off for frames 20-59 of 100. With partial sets (4 of
    5) every frame gives a set; with complete sets only (0) every frame the camera is right in
    does, so its queue of far-off stamps never pins the others. Either way the synchronizer
    names the camera and its offset while it is off."""
    out: list = []
    sync = ApproximateTimeSynchronizer(CAMS, 10, 0.05, min_cameras, out.append)
    period = S // 10
    bad = range(20, 60)
    for k in range(100):
        for cam in CAMS:
            shift = offset if cam == CAMS[-1] and k in bad else 0
            sync.add(cam, 1_700_000_000 * S + k * period + shift, k)
        if k == 30:
            offsets = sync.clock_offsets()
            assert offsets[CAMS[-1]] == offset and all(offsets[c] == 0 for c in CAMS[:-1])
    sync.flush()
    frames = sorted(s.items[CAMS[0]] for s in out)
    assert all(s.spread_ns < 0.05 * S for s in out)
    if offset > 0:  # its queue of stamps from the future is dropped when the clock is back
        assert sync.stats()["drop_clock_jump"] == 10
    if not min_cameras:
        assert frames == [k for k in range(100) if k not in bad]
        return
    assert frames == list(range(100))  # a set for every frame
    # the bad camera is missing from its bad frames and at most the first one after them (the
    # rig cannot know that its clock is back before its message comes)
    short = [s.items[CAMS[0]] for s in out if len(s.items) < 5]
    assert set(bad) <= set(short) <= set(bad) | {bad.stop}
    assert all(s.missing == (CAMS[-1],) for s in out if len(s.items) < 5)
    assert sync.stream_stats()[CAMS[-1]]["used"] >= 59


def test_stamps_outside_int64_are_refused() -> None:
    sync = ApproximateTimeSynchronizer(["a"], 1, 0.05, 0, lambda s: None)
    with pytest.raises(ValueError, match="int64"):
        sync.add("a", 2**70, None)
    assert sync.stats()["received"] == 0


def _shift_camera(src: Path, dst: Path, topic: str, frames: range, offset: int, repeat: int) -> list[int]:
    """Copy a bag `repeat` times one after another (frame times continue), shifting the header
    stamps of `topic`'s messages in `frames` by `offset`. Returns the frame times."""
    with BagReader(src) as reader:
        msgs = list(reader.messages())
        types = dict(reader.topics)
    t0 = min(m.log_time_ns for m in msgs)
    span = max(m.log_time_ns for m in msgs) - t0 + S // 5
    times = sorted({m.log_time_ns for m in msgs if m.msgtype in IMAGE_TYPES})
    frame_times = []
    with BagWriter(dst) as w:
        for t, msgtype in types.items():
            w.add_topic(t, msgtype)
        for r in range(repeat):
            frame_times += [s + r * span for s in times]
            for m in msgs:
                msg = deserialize(m.data, m.msgtype)
                log = m.log_time_ns + r * span
                stamp = stamp_to_ns(msg.header.stamp) + r * span
                index = times.index(m.log_time_ns) + r * len(times)
                if m.topic == topic and index in frames:
                    stamp += offset
                msg.header.stamp = time_msg(stamp)
                w.write(m.topic, log, serialize(msg, m.msgtype))
    return frame_times


def test_replay_with_one_camera_years_ahead_keeps_every_set(tmp_path, demo_dir) -> None:
    """5 cameras, the last one's clock jumps 12 years ahead for 4 of 10 frames: with
    min_cameras 4 every frame time the other four cover gives a set."""
    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag_calib, _ = make_bag(
        demo_dir, tmp_path / "base.mcap", calib, CAMS, BagOptions(scale=0.1, max_frames=2, compressed=False)
    )
    bag = tmp_path / "clock.mcap"
    bad = range(3, 7)
    frames = _shift_camera(
        tmp_path / "base.mcap", bag, bag_calib.image_topics[CAMS[-1]], bad, YEARS, repeat=5
    )
    assert len(frames) == 10
    res = replay(bag, tmp_path / "out.mcap", bag_calib, _fast_config(4), ReplayOptions(progress=False))
    assert sorted(res.stamps) == frames
    assert len(bad) <= res.sync_stats["partial_sets"] <= len(bad) + 1


def _fast_config(min_cameras: int = 0) -> Config:
    cfg = Config()
    cfg.estimator.model = "identity"
    cfg.estimator.tracker.enabled = False
    cfg.estimator.views2d.input_width, cfg.estimator.views2d.input_height = 328, 184
    cfg.sync.min_cameras = min_cameras
    return cfg


def test_replay_rejects_only_the_bad_camera_image_and_says_so(tmp_path, demo_dir, capsys):
    """One camera's image per frame is broken (a size that is no uniform rescale of its
    calibration, a bad step, short data): the set goes on without it; the summary counts it."""
    import numpy as np

    from light3dpose_ros.bags.replay import rejected_summary

    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag_calib, _ = make_bag(
        demo_dir, tmp_path / "base.mcap", calib, CAMS, BagOptions(scale=0.1, max_frames=3, compressed=False)
    )
    with BagReader(tmp_path / "base.mcap") as reader:
        msgs = list(reader.messages())
        types = dict(reader.topics)
    frame = {t: i for i, t in enumerate(sorted({m.log_time_ns for m in msgs}))}
    breaks = {0: ("00_06", "size"), 1: ("00_12", "step"), 2: ("00_13", "short")}
    with BagWriter(tmp_path / "bad.mcap") as w:
        for t, msgtype in types.items():
            w.add_topic(t, msgtype)
        for m in msgs:
            msg = deserialize(m.data, m.msgtype)
            cam, how = breaks[frame[m.log_time_ns]]
            if m.topic == bag_calib.image_topics[cam]:
                if how == "size":  # 1.5x wider only
                    w2 = msg.width * 3 // 2
                    msg.width, msg.step = w2, w2 * 3
                    msg.data = np.zeros(w2 * 3 * msg.height, np.uint8)
                elif how == "step":
                    msg.step = 7
                else:
                    msg.data = msg.data[:100]
            w.write(m.topic, m.log_time_ns, serialize(msg, m.msgtype))
    res = replay(
        tmp_path / "bad.mcap", tmp_path / "out.mcap", bag_calib, _fast_config(), ReplayOptions(progress=False)
    )
    assert len(res.stamps) == 3 and res.skipped == 0
    assert res.rejected == {("bad image", "00_06"): 1, ("bad image", "00_12"): 1, ("bad image", "00_13"): 1}
    assert rejected_summary(res.rejected) == ("rejected 3: bad image 3 (00_06 1, 00_12 1, 00_13 1)")


class _Log:
    def __init__(self) -> None:
        self.warnings: list[str] = []

    def info(self, message: str) -> None:
        pass

    def warning(self, message: str) -> None:
        self.warnings.append(message)

    def error(self, message: str) -> None:
        self.warnings.append(message)


def test_node_core_names_the_bad_clock_and_diagnostics_warn_while_sets_stop() -> None:
    """The live path (NodeCore, no ROS graph): one of 3 cameras jumps 12 years ahead; the
    other two keep producing sets (min_cameras 2); the node warns once naming the camera and
    its offset, and /diagnostics is a warning naming the camera whose images all drop."""
    from light3dpose_ros.node_core.core import NodeCore
    from light3dpose_ros.node_core.stages import Job, Stage

    done: list[Job] = []

    def work(job: Job) -> Job:
        done.append(job)
        return job

    log = _Log()
    core = NodeCore(["a", "b", "c"], [Stage("s", work)], log, slop=0.05, min_cameras=2)
    core.start()
    try:
        for k in range(40):
            for cam in "abc":
                core.add(cam, 1000 * S + k * S // 10 + (YEARS if cam == "c" and k >= 10 else 0), k)
            core.flush(5.0)
            if k == 9:
                assert not core.diagnostics().warn
        d = core.diagnostics()
    finally:
        core.close()
    clock = [w for w in log.warnings if "camera c: stamps" in w]
    assert len(clock) == 1 and "ahead of" in clock[0]
    offset = float(clock[0].split("stamps ")[1].split(" s ")[0])  # named once it stays out
    assert abs(offset - YEARS / 1e9) < 0.2  # of sets: to a frame
    assert d.warn and "camera c joined a set" in d.message and "+378432000" in d.message
    assert sorted({j.sync_set.items["a"][0] for j in done}) == list(range(40))


def test_node_core_diagnostics_warn_at_zero_sets_while_drops_climb() -> None:
    from light3dpose_ros.node_core.core import NodeCore
    from light3dpose_ros.node_core.stages import Stage

    core = NodeCore(["a", "b"], [Stage("s", lambda job: job)], _Log(), slop=0.05, min_cameras=0)
    for k in range(20):  # b always one slop late: nothing ever matches
        core.add("a", k * S // 10, k)
        core.add("b", k * S // 10 + S // 20, k)
    d = core.diagnostics()
    assert d.warn and "no set while" in d.message


def test_identical_stamps_arriving_early_are_no_clock_offset() -> None:
    """Under load one camera's images can arrive 1.6 s before the others' with the same stamps,
    so its latest stamp leads the rig's. Its images join sets, so it is not named as ahead; a
    camera 10 s ahead (beyond its queue: never in a set) is."""
    from light3dpose_ros.sync import ClockWatch

    lag = 8  # frames at 5 Hz: 1.6 s
    for offset, named in ((0, False), (10 * S, True)):
        sets: list = []
        sync = ApproximateTimeSynchronizer(["a", "b", "c"], 10, 0.05, 2, sets.append)
        watch, lines = ClockWatch(), []
        for k in range(40 + lag):
            if k < 40:
                sync.add("c", 1000 * S + k * S // 5 + offset, k)
                lines += watch.check(sync)
            if k >= lag:
                for cam in "ab":
                    sync.add(cam, 1000 * S + (k - lag) * S // 5, k - lag)
                    lines += watch.check(sync)
        sync.flush()
        assert bool(lines) == named, lines
        with_c = [s for s in sets if "c" in s.items]
        assert (len(with_c) >= 30) != named

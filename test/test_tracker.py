"""Tracker: stable ids, birth/death by stamps, gap filling, smoothing, determinism."""

from __future__ import annotations

import ast
import logging
from pathlib import Path

import numpy as np
import pytest

from light3dpose_ros.config import TrackerConfig
from light3dpose_ros.layout import NUM_JOINTS
from light3dpose_ros.tracker import Tracker
from light3dpose_ros.types import Skeleton3D

FPS = 10
STEP_NS = 1_000_000_000 // FPS
# A rough standing person (CMU14 order), feet at z=0, facing +x; the offsets are all we need.
TEMPLATE = np.array(
    [
        [0, 0, 1.50],
        [0.05, 0, 1.65],
        [0, -0.18, 1.45],
        [0, -0.22, 1.18],
        [0, -0.24, 0.92],
        [0, 0.18, 1.45],
        [0, 0.22, 1.18],
        [0, 0.24, 0.92],
        [0, -0.10, 0.95],
        [0, -0.11, 0.50],
        [0, -0.12, 0.08],
        [0, 0.10, 0.95],
        [0, 0.11, 0.50],
        [0, 0.12, 0.08],
    ]
)


def person(
    x: float, y: float, noise: float = 0.0, rng: np.random.Generator | None = None, drop: tuple[int, ...] = ()
) -> Skeleton3D:
    joints = TEMPLATE + np.array([x, y, 0.0])
    if noise:
        joints = joints + (rng or np.random.default_rng(0)).normal(0, noise, joints.shape)
    scores = np.full(NUM_JOINTS, 0.8)
    for j in drop:
        joints[j] = np.nan
        scores[j] = 0.0
    return Skeleton3D(joints=joints, joint_scores=scores, score=0.9)


def walk_sequence(frames: int = 40, seed: int = 0) -> list[list[Skeleton3D]]:
    """Two people walking in opposite directions 1.5 m apart, noisy, in shuffled order."""
    rng = np.random.default_rng(seed)
    seq = []
    for k in range(frames):
        t = k / FPS
        people = [person(-2 + 1.2 * t, 0.75, 0.01, rng), person(2 - 1.0 * t, -0.75, 0.01, rng)]
        if rng.random() < 0.5:
            people.reverse()
        seq.append(people)
    return seq


def run(tracker: Tracker, seq: list[list[Skeleton3D]], start_ns: int = 0) -> list[list[Skeleton3D]]:
    return [tracker.update(frame, start_ns + k * STEP_NS) for k, frame in enumerate(seq)]


def ids_by_side(outputs: list[list[Skeleton3D]]) -> dict[str, set[int]]:
    sides: dict[str, set[int]] = {"north": set(), "south": set()}
    for frame in outputs:
        for s in frame:
            sides["north" if s.joints[0, 1] > 0 else "south"].add(s.id)
    return sides


def test_two_walkers_keep_their_ids_through_shuffled_order():
    out = run(Tracker(TrackerConfig()), walk_sequence())
    sides = ids_by_side(out)
    assert len(sides["north"]) == 1 and len(sides["south"]) == 1
    assert sides["north"] != sides["south"]
    assert all(len(frame) == 2 for frame in out[1:])  # birth after 2 frames, then always 2
    assert out[0] == []


def test_birth_needs_consecutive_frames_and_false_positive_never_gets_an_id():
    tracker = Tracker(TrackerConfig(birth_frames=3))
    out = []
    for k in range(6):
        frame = [person(0, 0)]
        if k % 2 == 0:  # a ghost far away, every other frame: never 3 in a row
            frame.append(person(3.0, 3.0))
        out.append(tracker.update(frame, k * STEP_NS))
    assert [len(f) for f in out] == [0, 0, 1, 1, 1, 1]
    assert {s.id for f in out for s in f} == {0}


def test_short_occlusion_keeps_id_long_one_gives_new_id_never_reused():
    cfg = TrackerConfig(max_missed_frames=5, max_missed_seconds=10.0)
    tracker = Tracker(cfg)
    ids = []
    for k in range(30):
        t = k / FPS
        visible = not (5 <= k < 9) and not (15 <= k < 22)  # gap of 4 frames, then of 7
        frame = [person(-1 + 0.5 * t, 0)] if visible else []
        ids.append([s.id for s in tracker.update(frame, k * STEP_NS)])
    assert ids[4] == [0] and ids[9] == [0]  # 4 missed frames <= 5: same id
    assert ids[22] == [] and ids[23] == [1]  # 7 missed: died, re-born with a new id
    assert all(i in (0, 1) for f in ids for i in f)


def test_death_by_stamp_time_even_with_few_frames():
    tracker = Tracker(TrackerConfig(max_missed_frames=100, max_missed_seconds=0.5))
    for k in range(3):
        tracker.update([person(0, 0)], k * STEP_NS)
    late = 2 * STEP_NS + 600_000_000  # 0.6 s later, one frame later
    assert tracker.update([person(0, 0)], late) == []  # the old track is dead: a new tentative one
    assert [s.id for s in tracker.update([person(0, 0)], late + STEP_NS)] == [1]


def test_gate_rejects_far_detections():
    tracker = Tracker(TrackerConfig(gate=0.5))
    for k in range(3):
        tracker.update([person(0, 0)], k * STEP_NS)
    out = tracker.update([person(1.0, 0)], 3 * STEP_NS)  # 1 m jump: not the same person
    assert [s.id for s in out] == [0] and out[0].extra["coasted"]  # track 0 only predicted
    assert abs(out[0].joints[0, 0]) < 0.05
    out = tracker.update([person(1.0, 0)], 4 * STEP_NS)
    assert [s.id for s in out] == [0, 1] and not out[1].extra.get("coasted")


def test_missed_detection_is_coasted_briefly_then_dropped():
    cfg = TrackerConfig(coast_frames=2, joint_hold_frames=2, max_missed_frames=5)
    tracker = Tracker(cfg)
    for k in range(6):
        tracker.update([person(-1 + 0.12 * k, 0)], k * STEP_NS)
    coast = [tracker.update([], k * STEP_NS) for k in range(6, 10)]
    assert [len(f) for f in coast] == [1, 1, 0, 0]
    first, second = coast[0][0], coast[1][0]
    assert first.id == 0 and first.extra["coasted"]
    assert abs(first.joints[0, 0] - (-1 + 0.72)) < 0.05  # predicted along the walk
    assert second.score < first.score and np.all(second.joint_scores < first.joint_scores)
    assert [s.id for s in tracker.update([person(-1 + 1.2, 0)], 10 * STEP_NS)] == [0]
    off = Tracker(TrackerConfig(coast_frames=0))
    for k in range(4):
        off.update([person(0, 0)], k * STEP_NS)
    assert off.update([], 4 * STEP_NS) == []


def test_crossing_with_constant_velocity_keeps_ids():
    """Two people pass 0.1 m apart at 1.5 m/s each: only the prediction tells them apart."""
    tracker = Tracker(TrackerConfig(gate=0.5))
    rng = np.random.default_rng(1)
    east: set[int] = set()
    west: set[int] = set()
    for k in range(40):
        t = k / FPS
        a = person(-2.925 + 1.5 * t, 0.05, 0.005, rng)
        b = person(2.925 - 1.5 * t, -0.05, 0.005, rng)
        for s in tracker.update([b, a], k * STEP_NS):
            (east if (s.joints[0, 1] > 0) else west).add(s.id)
    assert len(east) == 1 and len(west) == 1 and east != west


def test_missing_joint_filled_briefly_then_never_invented():
    cfg = TrackerConfig(joint_hold_frames=2)
    tracker = Tracker(cfg)
    for k in range(5):
        tracker.update([person(0.1 * k, 0)], k * STEP_NS)
    held = [tracker.update([person(0.1 * k, 0, drop=(4,))], k * STEP_NS)[0] for k in range(5, 9)]
    assert np.all(np.isfinite(held[0].joints[4])) and np.all(np.isfinite(held[1].joints[4]))
    assert 4 in held[0].extra["filled_joints"]
    assert 0 < held[1].joint_scores[4] < held[0].joint_scores[4] <= 0.8
    assert np.all(np.isnan(held[2].joints[4])) and held[2].joint_scores[4] == 0.0
    assert np.all(np.isnan(held[3].joints[4]))
    # the filled wrist follows the walk (constant velocity), not the last position
    assert abs(held[1].joints[4, 0] - (0.6 + TEMPLATE[4, 0])) < 0.05
    # a joint never seen by a track is never reported
    t2 = Tracker(cfg)
    outs = [t2.update([person(0, 0, drop=(1,))], k * STEP_NS) for k in range(4)]
    assert all(np.all(np.isnan(s.joints[1])) for f in outs for s in f)


def test_smoothing_reduces_noise_and_does_not_lag_a_steady_walk():
    rng = np.random.default_rng(3)
    speed, frames = 1.2, 60
    raw_t, smooth_t = Tracker(TrackerConfig(smoothing=False)), Tracker(TrackerConfig())
    raw_rows: list[np.ndarray] = []
    smooth_rows: list[np.ndarray] = []
    truth_rows: list[np.ndarray] = []
    for k in range(frames):
        x = -3 + speed * k / FPS
        det = person(x, 0, 0.02, rng)
        r, s = raw_t.update([det], k * STEP_NS), smooth_t.update([det], k * STEP_NS)
        if k >= 10:
            raw_rows.append(r[0].joints)
            smooth_rows.append(s[0].joints)
            truth_rows.append(TEMPLATE + np.array([x, 0, 0]))
    raw, smooth, truth = np.array(raw_rows), np.array(smooth_rows), np.array(truth_rows)

    def acc(a: np.ndarray) -> float:
        return float(np.linalg.norm(a[2:] - 2 * a[1:-1] + a[:-2], axis=-1).mean())

    assert acc(smooth) < 0.5 * acc(raw)
    bias = (smooth - truth)[..., 0].mean()  # along the walking direction
    assert abs(bias) < 0.25 * speed / FPS  # well under one frame of lag
    assert np.linalg.norm(smooth - truth, axis=-1).mean() < np.linalg.norm(raw - truth, axis=-1).mean()
    # plain One Euro (no body-velocity prediction) trails the walker by much more
    plain_t, plain = Tracker(TrackerConfig(predict=False)), []
    rng = np.random.default_rng(3)
    for k in range(frames):
        out = plain_t.update([person(-3 + speed * k / FPS, 0, 0.02, rng)], k * STEP_NS)
        if k >= 10:
            plain.append(out[0].joints)
    plain_bias = (np.array(plain) - truth)[..., 0].mean()
    assert plain_bias < -0.3 * speed / FPS and abs(bias) < 0.25 * abs(plain_bias)


def test_smoothing_off_passes_joints_through():
    tracker = Tracker(TrackerConfig(smoothing=False, birth_frames=1))
    det = person(0.3, 0.2, 0.02)
    out = tracker.update([det], 0)
    np.testing.assert_array_equal(out[0].joints, det.joints)
    out = tracker.update([person(0.35, 0.2, 0.02, np.random.default_rng(5))], STEP_NS)
    assert out[0].id == 0


def test_same_input_twice_gives_identical_ids_and_joints():
    seq = walk_sequence(frames=30, seed=7)
    a = run(Tracker(TrackerConfig()), seq)
    tracker = Tracker(TrackerConfig())
    run(tracker, walk_sequence(frames=12, seed=9))  # some other run first...
    tracker.reset()  # ...then a fresh run on the same object
    for b in (run(Tracker(TrackerConfig()), seq), run(tracker, seq)):
        assert [[s.id for s in f] for f in a] == [[s.id for s in f] for f in b]
        for fa, fb in zip(a, b):
            for sa, sb in zip(fa, fb):
                np.testing.assert_array_equal(sa.joints, sb.joints)


def test_stamp_going_back_resets_with_warning_and_ids_are_not_reused(caplog):
    seq = walk_sequence(frames=10)
    tracker = Tracker(TrackerConfig())
    first = run(tracker, seq)
    with caplog.at_level(logging.WARNING, logger="light3dpose_ros.tracker"):
        second = run(tracker, seq)  # the bag loops: stamps start over
    assert any("went back" in r.message for r in caplog.records)
    assert tracker.stamp_resets == 1
    old = {s.id for f in first for s in f}
    new = {s.id for f in second for s in f}
    assert len(old) == 2 and len(new) == 2 and not old & new


def test_repeated_stamp_returns_previous_output():
    tracker = Tracker(TrackerConfig(birth_frames=1))
    out = tracker.update([person(0, 0)], 5)
    again = tracker.update([person(2, 2)], 5)
    assert [s.id for s in again] == [s.id for s in out]
    np.testing.assert_array_equal(again[0].joints, out[0].joints)


def test_input_skeletons_are_not_modified_and_empty_ones_ignored():
    det = person(0, 0)
    before = det.joints.copy()
    empty = Skeleton3D(joints=np.full((14, 3), np.nan), joint_scores=np.zeros(14), score=0.1)
    tracker = Tracker(TrackerConfig(birth_frames=1))
    out = tracker.update([det, empty], 0)
    assert len(out) == 1 and det.id == -1
    np.testing.assert_array_equal(det.joints, before)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="gate"):
        Tracker(TrackerConfig(gate=0.0))
    with pytest.raises(ValueError, match="birth_frames"):
        Tracker(TrackerConfig(birth_frames=0))


def test_tracker_imports_no_ros():
    src = Path(__file__).resolve().parents[1] / "light3dpose_ros" / "tracker.py"
    tree = ast.parse(src.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert not names & {"rclpy", "sensor_msgs", "geometry_msgs", "visualization_msgs"}


# -- the tracking benchmark (eval/tracking/) -------------------------------------------------------


def _seq_two_people(frames: int):
    from light3dpose_ros.eval.tracking.scenes import Sequence

    gt = np.array([[TEMPLATE + np.array([0.3 * k, y, 0]) for y in (-1.0, 1.0)] for k in range(frames)])
    return Sequence(
        "hand",
        np.arange(frames, dtype=np.int64) * STEP_NS,
        gt,
        np.ones((frames, 2), dtype=bool),
        [[] for _ in range(frames)],
        2.0,
        "",
    )


def test_clear_mot_counts_switches_misses_false_positives_and_idf1():
    from light3dpose_ros.eval.tracking.metrics import clear_mot

    seq = _seq_two_people(8)

    def out(k: int, pid: int, p: int) -> Skeleton3D:
        return Skeleton3D(joints=seq.gt[k, p] + 0.02, joint_scores=np.ones(14), score=1, id=pid)

    outputs = []
    for k in range(8):
        if k < 4:
            frame = [out(k, 0, 0), out(k, 1, 1)]
        else:  # ids swapped from frame 4 on
            frame = [out(k, 1, 0), out(k, 0, 1)]
        if k == 2:
            frame = [out(k, 0, 0)]  # person 1 missed once: FN + a fragment
        if k == 6:
            frame.append(
                Skeleton3D(joints=TEMPLATE + np.array([9, 9, 0]), joint_scores=np.ones(14), score=0.3, id=7)
            )  # a false positive far away
        outputs.append(frame)
    m = clear_mot(seq, outputs, gap_frames=5)
    assert (m.gt, m.fn, m.fp, m.idsw, m.frag) == (16, 1, 1, 2, 1)
    assert m.mota == pytest.approx(1 - 4 / 16)
    # the best one-to-one mapping is the swapped one (4 + 4 frames; the first half gives 4 + 3):
    # IDTP = 8 over 16 GT + 16 outputs
    assert m.idf1 == pytest.approx(2 * 8 / 32)
    assert m.motp == pytest.approx(np.linalg.norm([0.02] * 3))


def test_benchmark_meets_the_goals_on_separated_walkers():
    from light3dpose_ros.eval.tracking.benchmark import evaluate

    reports = evaluate(TrackerConfig(), fps=15, seed=0, select=lambda sc: sc.name in ("walk", "occlusion"))
    assert [r.seq.name for r in reports] == ["walk", "occlusion"]
    for r in reports:
        assert r.seq.min_separation > 0.5
        assert r.mot.idsw == 0 and r.mot.mota > 0.9
        assert r.raw.jitter > 2 * r.smooth.jitter
        assert abs(r.smooth.lag) <= 1.0 and abs(r.raw.lag) <= 0.2
    assert reports[1].mot.frag <= 1  # the 4-frame occlusion keeps its id


def test_tracking_eval_command_prints_tables_and_writes_the_plot(tmp_path, capsys):
    import argparse

    import cv2

    from light3dpose_ros.eval.tracking.command import add_tracking_arguments, run_tracking_eval

    parser = argparse.ArgumentParser()
    add_tracking_arguments(parser)
    plot = tmp_path / "track.png"
    args = parser.parse_args(["--tracking-fps", "8", "--tracking-sweep", "", "--tracking-plot", str(plot)])
    rc = run_tracking_eval(args)
    text = capsys.readouterr().out
    for word in ("MOTA", "IDF1", "IDSW", "FRAG", "jitter raw", "lag", "leave_reenter"):
        assert word in text
    assert rc in (0, 1) and ("goals at 8 fps: met" in text) == (rc == 0)
    img = cv2.imread(str(plot))
    assert img is not None and img.shape[0] > 300 and img.std() > 10

"""The approximate-time synchronizer: message_filters semantics, tightest sets, partial sets,
drop counters, callback outside the lock. Pure Python, no ROS graph."""

from __future__ import annotations

import itertools
import random
import threading
from collections.abc import Callable

import pytest

from light3dpose_ros.sync import ApproximateTimeSynchronizer, SyncSet

S = 1_000_000_000  # ns per second


def collector() -> tuple[list[SyncSet], Callable[[SyncSet], None]]:
    out: list[SyncSet] = []
    return out, out.append


def test_pairs_combine_when_the_second_arrives() -> None:
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b"], 1, 0.1, 0, cb)
    for t in range(10):
        sync.add("a", t * S, ("a", t))
        assert len(out) == t
        sync.add("b", t * S, ("b", t))
        assert len(out) == t + 1
        assert out[-1].items == {"a": ("a", t), "b": ("b", t)}
        assert out[-1].stamp_ns == t * S and out[-1].complete
    assert sync.stats()["sets"] == 10 and sync.stats()["queued"] == 0


@pytest.mark.parametrize("n", range(1, 10))
def test_scrambled_sequences_recombine(n: int) -> None:
    """message_filters' own test: both streams arrive shuffled, every pair is found."""
    rng = random.Random(n)
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b"], n, 0.1, 0, cb)
    for t in rng.sample(range(n), n):
        sync.add("a", t * S, t)
    assert out == []
    for t in rng.sample(range(n), n):
        sync.add("b", t * S, t)
    assert sorted((s.items["a"], s.items["b"]) for s in out) == [(t, t) for t in range(n)]


def test_tightest_set_not_the_nearest_per_stream() -> None:
    """Nearest-per-stream would pick a=-30 ms with b=+45 ms (spread 75 ms > slop)."""
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b", "p"], 5, 0.05, 0, cb)
    ms = 1_000_000
    sync.add("a", 1000 * ms - 30 * ms, "a_early")
    sync.add("a", 1000 * ms + 35 * ms, "a_late")
    sync.add("b", 1000 * ms + 45 * ms, "b")
    sync.add("p", 1000 * ms, "p")
    assert len(out) == 1
    assert out[0].items == {"a": "a_late", "b": "b", "p": "p"}
    assert out[0].spread_ns == 45 * ms
    assert sync.pending() == {"a": [970 * ms], "b": [], "p": []}


def test_spread_equal_to_slop_is_rejected() -> None:
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b"], 5, 0.05, 0, cb)
    sync.add("a", 0, 0)
    sync.add("b", 50_000_000, 1)  # exactly slop: message_filters requires < slop
    assert out == []
    sync.add("b", 49_999_999, 2)
    assert len(out) == 1 and out[0].items["b"] == 2


def _brute_force_best(queues: dict[str, list[int]], name: str, stamp: int, slop: int) -> int | None:
    """Smallest spread over every combination holding (name, stamp): the product search."""
    others = [q for n, q in queues.items() if n != name]
    best = None
    for combo in itertools.product(*others):
        spread = max(*combo, stamp) - min(*combo, stamp)
        if spread < slop and (best is None or spread < best):
            best = spread
    return best


def test_matches_an_exhaustive_product_search() -> None:
    """Random jittered streams: a set is emitted exactly when one exists, with the least spread."""
    rng = random.Random(7)
    names = ["a", "b", "c", "d"]
    slop = 40_000_000
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(names, 4, slop / S, 0, cb)
    emitted = 0
    for frame in range(60):
        arrivals = [
            (n, frame * 100_000_000 + rng.randint(-30, 30) * 1_000_000) for n in names if rng.random() < 0.85
        ]
        rng.shuffle(arrivals)
        for name, stamp in arrivals:
            before = sync.pending()
            queue = sorted(set(before[name]) | {stamp})[-4:]
            before[name] = queue
            expected = _brute_force_best(before, name, stamp, slop) if stamp in queue else None
            sync.add(name, stamp, (name, stamp))
            if expected is None:
                assert len(out) == emitted
            else:
                assert len(out) == emitted + 1
                assert out[-1].spread_ns == expected and out[-1].stamps[name] == stamp
                emitted += 1
    assert emitted > 20


def test_min_cameras_goes_on_when_one_camera_stops() -> None:
    names = [f"cam{i}" for i in range(5)]
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(names, 10, 0.05, 4, cb, dead_after=0.5)
    rng = random.Random(3)
    for frame in range(20):
        alive = names if frame < 5 else names[:4]  # cam4 stops after frame 4
        for name in rng.sample(alive, len(alive)):
            sync.add(name, frame * S // 5 + rng.randint(-10, 10) * 1_000_000, frame)
    frames = [set(s.items.values()) for s in out]
    assert all(len(f) == 1 for f in frames)
    got = [f.pop() for f in frames]
    # Frames 5.. come out as partial sets; once cam4 is silent for dead_after, each partial set is
    # emitted as soon as its fourth camera arrives (not one frame later).
    assert got == list(range(20))
    assert all(s.complete for s in out[:5])
    assert all(s.missing == ("cam4",) and len(s.items) == 4 for s in out[5:])
    stats = sync.stats()
    assert stats["sets"] == 5 and stats["partial_sets"] == 15 and stats["queued"] == 0


def test_partial_set_waits_for_a_slow_camera() -> None:
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b", "c"], 10, 0.05, 2, cb)
    sync.add("a", 0, "a0")
    sync.add("b", 1_000_000, "b0")
    assert out == []  # c may still come
    sync.add("c", 2_000_000, "c0")
    assert len(out) == 1 and out[0].complete
    sync.add("a", S, "a1")
    sync.add("b", S, "b1")
    assert out[-1].complete  # c0 came just before, c is alive: wait...
    sync.add("a", S + 60_000_000, "a2")  # ...a moved past the window, c has not
    assert len(out) == 1
    sync.add("c", S + 200_000_000, "c2")  # c moved past: the a1/b1 set can no longer complete
    assert len(out) == 2 and out[1].items == {"a": "a1", "b": "b1"} and out[1].missing == ("c",)


def test_drop_reasons_are_counted() -> None:
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b"], 2, 0.01, 0, cb)  # complete sets only
    sync.add("zz", 0, None)  # unknown camera
    sync.add("a", 0, 1)
    sync.add("a", 0, 2)  # duplicate stamp replaces
    sync.add("a", S, 3)
    sync.add("a", 2 * S, 4)  # pushes stamp 0 out of the full queue
    stats = sync.stats()
    assert (
        stats["drop_unknown_camera"],
        stats["drop_duplicate"],
        stats["drop_queue_overflow"],
        stats["drop_unmatched"],
    ) == (1, 1, 1, 0)
    sync.add("b", S, 5)
    assert len(out) == 1 and out[0].items == {"a": 3, "b": 5}

    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b", "c"], 5, 0.01, 2, cb)  # partial sets allowed
    sync.add("a", 0, 1)
    sync.add("b", S, 2)  # a's stamp 0 can no longer get a partner
    assert sync.stats()["drop_unmatched"] == 1 and out == []
    sync.flush()  # b alone is below min_cameras
    assert sync.stats()["drop_unmatched"] == 2 and sync.stats()["queued"] == 0


def test_flush_emits_pending_partial_sets() -> None:
    out, cb = collector()
    sync = ApproximateTimeSynchronizer(["a", "b", "c"], 5, 0.05, 2, cb)
    sync.add("a", 0, 0)
    sync.add("b", 0, 0)
    assert out == []  # c is alive (counted as heard at start)
    sync.flush()
    assert len(out) == 1 and out[0].missing == ("c",)


def test_callback_runs_outside_the_lock() -> None:
    """A callback that calls back into the synchronizer (as a thread hand-off may) must not hang."""
    out: list[SyncSet] = []
    seen_stats: list[dict] = []

    def callback(s: SyncSet) -> None:
        seen_stats.append(sync.stats())  # would deadlock under a non-reentrant lock
        out.append(s)
        if len(out) == 1:
            sync.add("a", 5 * S, "nested")

    sync = ApproximateTimeSynchronizer(["a", "b"], 5, 0.05, 0, callback)

    def feed() -> None:
        sync.add("a", 0, 0)
        sync.add("b", 0, 0)
        sync.add("b", 5 * S, 1)

    worker = threading.Thread(target=feed, daemon=True)
    worker.start()
    worker.join(timeout=5)
    assert not worker.is_alive(), "synchronizer deadlocked: callback ran under its lock"
    assert len(out) == 2 and out[1].items == {"a": "nested", "b": 1}
    assert seen_stats[0]["sets"] == 1


def test_bad_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="min_cameras"):
        ApproximateTimeSynchronizer(["a", "b"], 5, 0.05, 3, print)
    with pytest.raises(ValueError, match="distinct"):
        ApproximateTimeSynchronizer(["a", "a"], 5, 0.05, 0, print)
    with pytest.raises(ValueError, match="slop"):
        ApproximateTimeSynchronizer(["a"], 5, 0.0, 0, print)


def test_never_used_names_a_stream_off_the_rigs_clock_with_its_offset() -> None:
    sets: list[SyncSet] = []
    sync = ApproximateTimeSynchronizer(["a", "b", "c"], 5, 0.01, 2, sets.append)
    for i in range(10):
        t = i * 100_000_000
        sync.add("a", t, i)
        sync.add("b", t, i)
        sync.add("c", t + 5_000_000_000, i)  # 5 s off
    sync.flush()
    assert sets and all("c" not in s.items for s in sets)
    assert sync.never_used() == {"c": (10, pytest.approx(5.0))}

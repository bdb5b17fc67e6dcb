"""Synchronizer cost per message: ours (sliding window, O(N x queue)) beside a message_filters-style
product search (queue^(N-1) combinations), same streams, same run.

    .venv/bin/python -m bench.bench_sync [--cameras 10] [--queue 30] [--scenario all]

Streams: N cameras, stamps jittered, arrival order shuffled within a frame, some messages lost,
in two scenarios (see SCENARIOS): a healthy 30 Hz rig, where a product search usually stops at
its first combination, and a dense one (100 Hz, one camera's clock 45 ms off), where it walks
through many. Prints microseconds per message (median, mean, p99), the sets each emitted, and
the ratio.
"""

from __future__ import annotations

import argparse
import itertools
import random
import statistics
import sys
import time
from typing import TypedDict

from light3dpose_ros.sync import ApproximateTimeSynchronizer


class ProductSearchSynchronizer:
    """The algorithm of message_filters' Python ApproximateTimeSynchronizer (ros2/message_filters,
    rewritten here): per queue a dict stamp -> msg; on each message the other queues' stamps
    within slop of it, sorted by distance, and the first combination of their product whose
    spread is < slop is emitted; the callback runs under the lock."""

    def __init__(self, names: list[str], queue_size: int, slop: float, callback) -> None:
        self.index = {n: i for i, n in enumerate(names)}
        self.queues: list[dict[int, object]] = [{} for _ in names]
        self.queue_size, self.slop = queue_size, int(slop * 1e9)
        self.callback = callback
        self.combinations = 0

    def add(self, name: str, stamp: int, item: object) -> None:
        q = self.index[name]
        mine = self.queues[q]
        mine[stamp] = item
        while len(mine) > self.queue_size:
            del mine[min(mine)]
        candidates = []
        for i, other in enumerate(self.queues):
            if i == q:
                continue
            near = sorted((abs(s - stamp), s) for s in other if abs(s - stamp) <= self.slop)
            if not near:
                return
            candidates.append([s for _, s in near])
        for combo in itertools.product(*candidates):
            self.combinations += 1
            stamps = list(combo)
            stamps.insert(q, stamp)
            if max(stamps) - min(stamps) < self.slop:
                items = [queue.pop(s) for queue, s in zip(self.queues, stamps)]
                self.callback(items)
                return


def streams(
    n: int, frames: int, rate: float, jitter: float, loss: float, skew: float, seed: int
) -> list[tuple[str, int]]:
    rng = random.Random(seed)
    out = []
    for f in range(frames):
        base = int(f * 1e9 / rate)
        msgs = [
            (f"cam{c}", base + int((rng.uniform(-jitter, jitter) + (skew if c == n - 1 else 0.0)) * 1e9))
            for c in range(n)
            if rng.random() >= loss
        ]
        rng.shuffle(msgs)
        out.extend(msgs)
    return out


def run(sync_add, messages: list[tuple[str, int]]) -> list[float]:
    times = []
    for name, stamp in messages:
        t0 = time.perf_counter()
        sync_add(name, stamp, stamp)
        times.append(time.perf_counter() - t0)
    return times


class Scenario(TypedDict):
    """The streams of one scenario: bench()'s arguments after the rig's."""

    rate: float  # Hz
    jitter: float  # s, uniform +-
    loss: float  # fraction of messages dropped
    skew: float  # s, the last camera's clock offset
    messages: int  # in all cameras together


SCENARIOS: dict[str, Scenario] = {
    # a healthy rig: 30 Hz, 12 ms jitter, 10% loss
    "healthy": dict(rate=30.0, jitter=0.012, loss=0.1, skew=0.0, messages=3000),
    # many stamps within slop (100 Hz) and one camera's clock 45 ms off: few valid sets, and a
    # product search walks through many combinations before giving up
    "dense": dict(rate=100.0, jitter=0.012, loss=0.1, skew=0.045, messages=300),
}


def bench(
    cameras: int, queue: int, slop: float, rate: float, jitter: float, loss: float, skew: float, messages: int
) -> None:
    names = [f"cam{c}" for c in range(cameras)]
    msgs = streams(cameras, max(1, messages // cameras), rate, jitter, loss, skew, seed=1)
    ours_sets: list = []
    ours = ApproximateTimeSynchronizer(names, queue, slop, 0, ours_sets.append)
    theirs_sets: list = []
    theirs = ProductSearchSynchronizer(names, queue, slop, theirs_sets.append)
    partial_sets: list = []
    partial = ApproximateTimeSynchronizer(names, queue, slop, cameras - 1, partial_sets.append)
    # take turns in chunks so that load from other processes hits all alike
    t_ours: list[float] = []
    t_theirs: list[float] = []
    t_partial: list[float] = []
    for start in range(0, len(msgs), 100):
        chunk = msgs[start : start + 100]
        t_ours += run(ours.add, chunk)
        t_theirs += run(theirs.add, chunk)
        t_partial += run(partial.add, chunk)
    print(
        f"{cameras} cameras at {rate:g} Hz, queue {queue}, slop {slop} s, jitter "
        f"+-{jitter * 1e3:g} ms, {loss:.0%} lost, last camera skewed by {skew * 1e3:g} ms: "
        f"{len(msgs)} messages"
    )
    print(f"  {'synchronizer':<44} {'median us':>10} {'mean us':>10} {'p99 us':>10} {'sets':>6}")
    rows = [
        ("ours, complete sets (sliding window)", t_ours, len(ours_sets)),
        ("message_filters-style product search", t_theirs, len(theirs_sets)),
        (f"ours, partial sets >= {cameras - 1} cameras", t_partial, len(partial_sets)),
    ]
    for label, ts, n in rows:
        p99 = sorted(ts)[int(0.99 * (len(ts) - 1))]
        print(
            f"  {label:<44} {1e6 * statistics.median(ts):>10.1f} "
            f"{1e6 * statistics.fmean(ts):>10.1f} {1e6 * p99:>10.1f} {n:>6}"
        )
    print(
        f"  product search: {theirs.combinations} combinations tried "
        f"({theirs.combinations / len(msgs):.1f} per message)"
    )
    print(
        f"  ratio product search / ours: mean {statistics.fmean(t_theirs) / statistics.fmean(t_ours):.1f}x, "
        f"median {statistics.median(t_theirs) / statistics.median(t_ours):.1f}x"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", type=int, default=10)
    parser.add_argument("--queue", type=int, default=30)
    parser.add_argument("--slop", type=float, default=0.05)
    parser.add_argument("--scenario", choices=[*SCENARIOS, "all"], default="all")
    parser.add_argument("--device", default="cpu", help="unused (pure Python)")
    args = parser.parse_args()
    from bench.machine import machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)
    for name in SCENARIOS if args.scenario == "all" else [args.scenario]:
        print(f"[{name}]")
        bench(args.cameras, args.queue, args.slop, **SCENARIOS[name])
    return 0


if __name__ == "__main__":
    sys.exit(main())

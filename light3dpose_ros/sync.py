"""Approximate-time synchronizer for N camera streams (no ROS import: testable anywhere).

Semantics follow message_filters' ApproximateTimeSynchronizer: one queue of `queue_size`
messages per stream (a full queue drops its oldest), stamps in integer nanoseconds, and a set is
emitted as soon as the message that completes it arrives: one message per stream whose stamps
spread less than `slop` seconds, all within `slop` of that new message. Emitted messages leave
their queues; sets may come out of stamp order if messages arrive out of order, as there.

What differs, on purpose:
- The callback runs after the lock is released, so heavy work in it never blocks `add` on other
  threads (hand it to a worker anyway: `add` waits for the callback to return).
- The search is a sliding window over the stamps within `slop` of the new message, merged from
  all queues: O(N x queue) per message (times a log for the sort), not message_filters'
  product over queue^(N-1) combinations. Among the sets it finds the tightest (smallest spread),
  each stream contributing its message closest to the new one.
- `min_cameras` < N allows partial sets, so one dead camera does not stop the rig. A partial set
  is emitted when it can no longer be completed: every stream missing from it has already sent a
  later message (stamp >= window start + slop) or has been silent for `dead_after` seconds, or
  stream time has moved `slop + wait` past its oldest message (stamps, not wall time, so a
  replay behaves like the live run). Partial sets assume each stream arrives roughly in order.
- One bad clock costs only its own frames. "Stream time" is each stream's latest stamp, and the
  reference for expiry is the newest of them, leaving out a stream that more streams trail by
  slop + wait or more than run with it: a camera far ahead (or one that sent a single stamp of
  2038) cannot expire everyone else's messages on arrival; one far behind only sees its own
  messages expire. A stream whose stamp jumps back by more than `max_jump`, to the other
  streams' time, drops its own queued later messages (they could never match again). For healthy streams
  (all within slop + wait of each other) the reference is the plain newest stamp.
- Every dropped message is counted by reason (`stats()`), and per stream (`stream_stats()`);
  `clock_offsets()` gives each stream's latest stamp minus the rig's (the lower median).
"""

from __future__ import annotations

import bisect
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .config import SyncConfig, check

DROP_REASONS = ("queue_overflow", "unmatched", "duplicate", "unknown_camera", "clock_jump")
"""queue_overflow: pushed out of a full queue; unmatched: expired (partial mode) or flushed without
enough cameras; duplicate: a second message with the same stamp on one stream replaced the first;
unknown_camera: `add` with a name not given to the constructor; clock_jump: queued messages of a
stream whose clock then jumped back by more than `max_jump` (they were far in its future)."""
MAX_STAMP_NS = (1 << 63) - 1
"""Stamps are int64 nanoseconds (builtin_interfaces/Time fits); larger ones are refused."""


@dataclass(frozen=True)
class SyncSet:
    """One synchronized set: the item of each present stream, with its stamp."""

    stamp_ns: int  # the set's stamp: its newest message's stamp
    stamps: dict[str, int]  # stream name -> stamp (ns), present streams only
    items: dict[str, Any]  # stream name -> the item given to `add`
    missing: tuple[str, ...] = field(default=())  # streams absent from a partial set

    @property
    def complete(self) -> bool:
        return not self.missing

    @property
    def spread_ns(self) -> int:
        return max(self.stamps.values()) - min(self.stamps.values())


def usable_min_cameras(min_cameras: int, cameras: int, warn: Callable[[str], Any]) -> int:
    """`min_cameras` for a rig of `cameras` streams: above their number it means all (0), with
    a warning, so a params file written for a larger rig still runs (nodes and replay)."""
    if min_cameras > cameras:
        warn(f"min_cameras {min_cameras} > {cameras} usable cameras: using all")
        return 0
    return min_cameras


class ApproximateTimeSynchronizer:
    """Match messages of `names` by stamp; call `callback(SyncSet)` for each set, outside the lock.

    queue_size: messages kept per stream; slop: seconds (max spread within a set, exclusive, as
    in message_filters); min_cameras: 0 or len(names) = only complete sets, else the fewest
    streams a partial set may have; wait: seconds of stream time a partial set waits beyond its
    window for the missing streams (default: slop); dead_after: seconds of silence after which a
    stream is not waited for at all (a dead camera costs no latency); max_jump: seconds a
    stream's stamp may go back to the others' before its queued later messages are dropped
    (`clock_jump`).
    """

    def __init__(
        self,
        names: Sequence[str],
        queue_size: int,
        slop: float,
        min_cameras: int,
        callback: Callable[[SyncSet], Any],
        wait: float | None = None,
        dead_after: float = 1.0,
        max_jump: float = 1.0,
    ) -> None:
        names = [str(n) for n in names]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"synchronizer: expected distinct stream names, got {names}")
        for key, value in (("queue_size", queue_size), ("slop", slop), ("min_cameras", min_cameras)):
            check(SyncConfig, key, value, "synchronizer")
        if min_cameras > len(names):
            raise ValueError(
                f"synchronizer: min_cameras must be 0..{len(names)} (0 = all), got {min_cameras}"
            )
        wait = slop if wait is None else wait
        if not 0 <= wait < 1e9:
            raise ValueError(f"synchronizer: wait must be >= 0 seconds, got {wait}")
        self.names = tuple(names)
        self.queue_size = int(queue_size)
        self.slop_ns = int(round(slop * 1e9))
        self.wait_ns = int(round(wait * 1e9))
        if not (0 <= dead_after < 1e9 and 0 < max_jump < 1e9):
            raise ValueError(
                f"synchronizer: dead_after and max_jump must be finite seconds "
                f"(>= 0, > 0), got {dead_after}, {max_jump}"
            )
        self.dead_ns = int(round(dead_after * 1e9))
        self.jump_ns = int(round(max_jump * 1e9))
        self.min_cameras = len(names) if min_cameras == 0 else int(min_cameras)
        self.callback = callback
        self._index = {n: i for i, n in enumerate(names)}
        self._lock = threading.Lock()
        self._stats = {"received": 0, "sets": 0, "partial_sets": 0, **{f"drop_{r}": 0 for r in DROP_REASONS}}
        self._per_stream = {n: {"received": 0, "used": 0, "dropped": 0} for n in self.names}
        self._started = False  # reset() sets the queues and this flag
        self.reset()

    # --- public -------------------------------------------------------------------------------
    def add(self, name: str, stamp_ns: int, item: Any) -> None:
        """Queue one message; emit every set it completes or that expired.
        Raises ValueError for a stamp outside int64 nanoseconds (nothing is queued)."""
        stamp_ns = int(stamp_ns)
        if not -MAX_STAMP_NS <= stamp_ns <= MAX_STAMP_NS:
            raise ValueError(f"synchronizer: stamp {stamp_ns} ns outside int64 nanoseconds")
        with self._lock:
            self._stats["received"] += 1
            q = self._index.get(name)
            if q is None:
                self._stats["drop_unknown_camera"] += 1
                return
            self._per_stream[name]["received"] += 1
            if not self._started:  # streams not heard from yet count as heard now (for dead_after)
                self._newest = [stamp_ns] * len(self.names)
                self._started = True
            if self._newest[q] - stamp_ns > self.jump_ns and self._back_in_line(q, stamp_ns):
                self._drop_after(q, stamp_ns + self.jump_ns)
            self._insert(q, stamp_ns, item)
            self._newest[q] = stamp_ns  # the latest, not the largest: a clock may come back
            self._heard[q] = True
            ready = self._expire(force=False)
            if self._queued(q, stamp_ns):  # not taken by an expired partial set
                full = self._search(q, stamp_ns, len(self.names))
                if full is not None:
                    ready.append(self._take(full, stamp_ns))
        for sync_set in ready:
            self.callback(sync_set)

    def flush(self) -> None:
        """Emit every pending partial set now and drop the rest (end of a bag)."""
        with self._lock:
            ready = self._expire(force=True)
        for sync_set in ready:
            self.callback(sync_set)

    def reset(self) -> None:
        """Forget all queued messages (stats are kept)."""
        with getattr(self, "_lock", threading.Lock()):
            self._stamps: list[list[int]] = [[] for _ in self.names]
            self._items: list[list[Any]] = [[] for _ in self.names]
            self._newest = [0] * len(self.names)
            self._heard = [False] * len(self.names)
            self._started = False

    def stream_stats(self) -> dict[str, dict[str, int]]:
        """Per stream: received, used (in an emitted set), dropped (any reason)."""
        with self._lock:
            return {n: dict(v) for n, v in self._per_stream.items()}

    def never_used(self) -> dict[str, tuple[int, float]]:
        """Streams received from but never in an emitted set: name -> (messages received, its
        clock offset in seconds, `clock_offsets`): a camera whose clock is off the rig's."""
        offsets = self.clock_offsets()
        return {
            name: (st["received"], offsets.get(name, 0) / 1e9)
            for name, st in self.stream_stats().items()
            if st["received"] and not st["used"]
        }

    def latest_stamps(self) -> dict[str, int]:
        """Per stream heard from: its latest stamp (ns); {} before every stream was heard."""
        with self._lock:
            return dict(zip(self.names, self._newest)) if self._started else {}

    def clock_offsets(self) -> dict[str, int]:
        """Per stream heard from: its latest stamp minus the lower median of all latest (ns)."""
        with self._lock:
            if not self._started:
                return {}
            mid = sorted(self._newest)[(len(self.names) - 1) // 2]
            return {n: v - mid for n, v in zip(self.names, self._newest)}

    def stats(self) -> dict[str, int]:
        """Counters: received, sets, partial_sets, drop_<reason> (see DROP_REASONS), queued."""
        with self._lock:
            out = dict(self._stats)
            out["queued"] = sum(len(s) for s in self._stamps)
        return out

    # --- internals (lock held) ------------------------------------------------------------------
    def _queued(self, q: int, stamp: int) -> bool:
        stamps = self._stamps[q]
        i = bisect.bisect_left(stamps, stamp)
        return i < len(stamps) and stamps[i] == stamp

    def _drop(self, q: int, reason: str, n: int = 1) -> None:
        self._stats[f"drop_{reason}"] += n
        self._per_stream[self.names[q]]["dropped"] += n

    def _back_in_line(self, q: int, stamp: int) -> bool:
        """True if `stamp` is within max_jump of the other streams' lower median (stream q's
        clock jumped back to the rig's: its queued stamps far ahead were a bad clock)."""
        others = sorted(v for o, (v, h) in enumerate(zip(self._newest, self._heard)) if h and o != q)
        return bool(others) and abs(stamp - others[(len(others) - 1) // 2]) <= self.jump_ns

    def _drop_after(self, q: int, stamp: int) -> None:
        """Drop stream q's queued messages with stamps > `stamp` (its clock jumped back)."""
        i = bisect.bisect_right(self._stamps[q], stamp)
        n = len(self._stamps[q]) - i
        if n:
            del self._stamps[q][i:], self._items[q][i:]
            self._drop(q, "clock_jump", n)

    def _insert(self, q: int, stamp: int, item: Any) -> None:
        stamps, items = self._stamps[q], self._items[q]
        i = bisect.bisect_left(stamps, stamp)
        if i < len(stamps) and stamps[i] == stamp:
            items[i] = item
            self._drop(q, "duplicate")
            return
        stamps.insert(i, stamp)
        items.insert(i, item)
        if len(stamps) > self.queue_size:
            del stamps[0], items[0]
            self._drop(q, "queue_overflow")

    def _search(self, q: int, stamp: int, need: int) -> dict[int, int] | None:
        """The tightest set containing (q, stamp) with >= `need` streams: {stream: stamp}.

        Sliding window over the stamps within slop of the pivot, merged and sorted (the
        "smallest range covering k lists" sweep): for each right end the window is cut to a
        spread < slop, then shrunk from the left while its left stream has another stamp inside.
        Best = most streams, then smallest spread; each stream then gives its stamp closest to
        the pivot inside that window.
        """
        slop = self.slop_ns
        cand: list[tuple[int, int]] = []
        absent_allowed = len(self.names) - need
        for other, stamps in enumerate(self._stamps):
            if other != q:
                lo = bisect.bisect_right(stamps, stamp - slop)
                hi = bisect.bisect_left(stamps, stamp + slop, lo)
                if lo == hi:
                    absent_allowed -= 1
                    if absent_allowed < 0:
                        return None  # the common case: a stream has nothing near yet
                else:
                    cand.extend((s, other) for s in stamps[lo:hi])
        cand.append((stamp, q))
        cand.sort()
        pivot = cand.index((stamp, q))
        counts = [0] * len(self.names)
        distinct, left = 0, 0
        best: tuple[int, int, int, int] | None = None  # (-streams, spread, left, right)
        for right in range(len(cand)):
            s_r, o_r = cand[right]
            counts[o_r] += 1
            distinct += counts[o_r] == 1
            while s_r - cand[left][0] >= slop:  # spread must stay < slop
                counts[cand[left][1]] -= 1
                distinct -= counts[cand[left][1]] == 0
                left += 1
            while counts[cand[left][1]] > 1:  # same streams, tighter window
                counts[cand[left][1]] -= 1
                left += 1
            if left > pivot:
                break  # the pivot fell out: no later window has it
            if right < pivot or distinct < need:
                continue
            key = (-distinct, s_r - cand[left][0], left, right)
            if best is None or key < best:
                best = key
        if best is None:
            return None
        chosen: dict[int, int] = {q: stamp}
        for s, o in cand[best[2] : best[3] + 1]:
            if o not in chosen or abs(s - stamp) < abs(chosen[o] - stamp):
                chosen[o] = s
        return chosen

    def pending(self) -> dict[str, list[int]]:
        """Queued stamps per stream (a snapshot, for tests and diagnostics)."""
        with self._lock:
            return {n: list(s) for n, s in zip(self.names, self._stamps)}

    def _take(self, chosen: dict[int, int], pivot_stamp: int) -> SyncSet:
        stamps: dict[str, int] = {}
        items: dict[str, Any] = {}
        for o in sorted(chosen):
            i = bisect.bisect_left(self._stamps[o], chosen[o])
            stamps[self.names[o]] = self._stamps[o].pop(i)
            items[self.names[o]] = self._items[o].pop(i)
            self._per_stream[self.names[o]]["used"] += 1
        missing = tuple(n for i, n in enumerate(self.names) if i not in chosen)
        self._stats["partial_sets" if missing else "sets"] += 1
        return SyncSet(max(stamps.values()), stamps, items, missing)

    def _expire(self, force: bool) -> list[SyncSet]:
        """Partial sets (or drops) for the oldest queued messages that can no longer complete."""
        ready: list[SyncSet] = []
        if self.min_cameras == len(self.names) and not force:
            return ready  # message_filters semantics: messages leave only by matching/overflow
        newest = self._reference()
        while True:
            heads = [(s[0], q) for q, s in enumerate(self._stamps) if s]
            if not heads:
                return ready
            stamp, q = min(heads)
            chosen = self._search(q, stamp, self.min_cameras)
            expired = force or newest - stamp >= self.slop_ns + self.wait_ns
            if chosen is not None and not expired:
                start = min(chosen.values())
                expired = all(
                    self._newest[o] >= start + self.slop_ns or self._newest[o] < start - self.dead_ns
                    for o in range(len(self.names))
                    if o not in chosen
                )
            if not expired:
                return ready
            if chosen is None:
                del self._stamps[q][0], self._items[q][0]
                self._drop(q, "unmatched")
            else:
                ready.append(self._take(chosen, stamp))

    def _reference(self) -> int:
        """Stream time for expiry: the newest latest stamp of the streams heard from, leaving
        out a stream that more streams trail by >= slop + wait than run with it (within slop +
        wait): one clock far ahead cannot expire the others' messages; streams that run
        together (healthy ones) give the plain newest stamp, as message_filters' expiry."""
        heard = sorted(v for v, h in zip(self._newest, self._heard) if h)
        if not heard:
            return max(self._newest)
        gap = self.slop_ns + self.wait_ns
        keep = []
        for v in heard:
            behind = bisect.bisect_right(heard, v - gap)
            near = bisect.bisect_left(heard, v + gap) - behind
            if behind <= near:
                keep.append(v)
        return max(keep)


class ClockWatch:
    """Names a camera whose clock is off the rig's: one warning per camera and kind (ahead,
    behind) when its latest stamp is more than `limit` seconds from the lower median of the
    streams' latest stamps (`ApproximateTimeSynchronizer.clock_offsets`) and its images do not
    join sets meanwhile. The second condition tells stamps from arrival: under load one
    camera's messages may arrive seconds before the others' with the same stamps (its latest
    stamp then leads), yet they join sets once the others' arrive. A camera is named when none
    of its images joined a set since it was first seen off, although the rig's stamps have
    since passed its stamp of then (plus `limit`), or it sent 2 x queue_size more images (its
    queue turned over: a clock years off, which the rig never reaches)."""

    def __init__(self, limit: float = 1.0) -> None:
        self.limit_ns = int(limit * 1e9)
        self.warned: set[tuple[str, str]] = set()
        self._since: dict[str, tuple[int, int, int]] = {}  # used, received, stamp: when seen

    def check(self, sync: ApproximateTimeSynchronizer) -> list[str]:
        """Warnings not given before, one line each."""
        lines: list[str] = []
        offsets = sync.clock_offsets()
        if not offsets:
            return lines
        streams, latest = sync.stream_stats(), sync.latest_stamps()
        for camera, offset in offsets.items():
            if abs(offset) <= self.limit_ns:
                self._since.pop(camera, None)
                continue
            st = streams[camera]
            first = self._since.setdefault(camera, (st["used"], st["received"], latest[camera]))
            if st["used"] > first[0]:  # it still joins sets: arrival, not its clock
                self._since[camera] = (st["used"], st["received"], latest[camera])
                continue
            rig = latest[camera] - offset  # the median stream's latest stamp
            passed = offset > 0 and rig > first[2] + self.limit_ns  # (behind: never)
            if not passed and st["received"] - first[1] < 2 * sync.queue_size:
                continue
            kind = "ahead of" if offset > 0 else "behind"
            if (camera, kind) not in self.warned:
                self.warned.add((camera, kind))
                lines.append(
                    f"camera {camera}: stamps {abs(offset) / 1e9:.3f} s {kind} the "
                    f"rig's (median camera); its images cannot join sets while so"
                )
        return lines

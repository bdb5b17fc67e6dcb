"""`light3dpose play IN [--rate R] [--loop]`: publish a bag into the live ROS graph.

Our stand-in for `ros2 bag play` (which no package registry carries). Messages keep their
recorded spacing (log times, divided by `--rate`) and are published as the stored CDR bytes
through rclpy's raw publishing: no deserialization, so any type whose Python message class is
installed plays exactly as recorded. Topics whose type has no installed message package are
skipped with a warning (they could not be subscribed to from Python either).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .reader import BagDamage, BagError, BagReader

LOG = logging.getLogger(__name__)
LATCHED = ("/tf_static",)


def message_class(msgtype: str) -> Any:
    """`pkg/msg/Name` -> the rclpy message class (ImportError/AttributeError if not installed)."""
    parts = msgtype.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    pkg, kind, name = parts
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class _Stop:
    """SIGINT / SIGTERM set a flag; the publishing loop ends cleanly."""

    def __init__(self) -> None:
        self.requested = False
        self._old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not the main thread: rely on the caller
                self._old[sig] = signal.signal(sig, self._handle)

    def _handle(self, *_: Any) -> None:
        self.requested = True

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _sleep_until(deadline: float, stop: _Stop) -> None:
    while not stop.requested:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        time.sleep(min(left, 0.05))


def play(
    bag: str | Path,
    rate: float = 1.0,
    loop: bool = False,
    topics: Sequence[str] | None = None,
    wait_subscribers: float = 0.0,
    start_delay: float = 0.0,
    node_name: str = "light3dpose_play",
) -> tuple[dict[str, int], BagDamage | None]:
    """Publish the bag (once, or until stopped with `loop`); returns the messages sent per
    topic and, for a damaged bag, where playing stopped."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    if rate <= 0:
        raise ValueError(f"play: --rate must be > 0, got {rate}")
    stop = _Stop()
    sent: dict[str, int] = {}
    damage: BagDamage | None = None
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(node_name)
    try:
        with BagReader(bag) as reader:
            chosen = list(topics) if topics else sorted(reader.topics)
            unknown = [t for t in chosen if t not in reader.topics]
            if unknown:
                raise BagError(
                    f"{reader.path}: topic(s) {unknown} not in the bag; it has:\n{reader.describe_topics()}"
                )
            pubs = {}
            for topic in chosen:
                try:
                    cls = message_class(reader.topics[topic])
                except (ImportError, AttributeError, ValueError):
                    LOG.warning(
                        "%s: type %s has no installed Python message package; not played",
                        topic,
                        reader.topics[topic],
                    )
                    continue
                qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
                if topic in LATCHED:
                    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
                pubs[topic] = node.create_publisher(cls, topic, qos)
                sent[topic] = 0
            if not pubs:
                if reader.damage is not None:
                    raise BagError(f"{reader.damage}; nothing to play before the damage")
                raise BagError(f"{reader.path}: nothing to play (no topic with an installed type)")
            if wait_subscribers > 0:
                deadline = time.monotonic() + wait_subscribers
                while (
                    not stop.requested
                    and time.monotonic() < deadline
                    and not all(p.get_subscription_count() for t, p in pubs.items() if t not in LATCHED)
                ):
                    time.sleep(0.05)
                waiting = [t for t, p in pubs.items() if not p.get_subscription_count()]
                if waiting:
                    LOG.info("no subscriber yet on %s; playing anyway", waiting)
            if start_delay > 0:
                _sleep_until(time.monotonic() + start_delay, stop)
            n_pass = 0
            while not stop.requested:
                t_bag0, t_wall0 = None, time.monotonic()
                for raw in reader.messages(list(pubs)):
                    if stop.requested:
                        break
                    if t_bag0 is None:
                        t_bag0 = raw.log_time_ns
                    _sleep_until(t_wall0 + (raw.log_time_ns - t_bag0) / 1e9 / rate, stop)
                    if stop.requested:
                        break
                    pubs[raw.topic].publish(raw.data)
                    sent[raw.topic] += 1
                if reader.damage is not None:
                    damage = reader.damage
                    break
                n_pass += 1
                if not loop or t_bag0 is None:
                    break
            # let the middleware hand the last messages over before the node goes away
            _sleep_until(time.monotonic() + 0.2, stop)
    finally:
        node.destroy_node()
        if own_context and rclpy.ok():
            rclpy.shutdown()
        stop.restore()
    return sent, damage


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="rosbag2 directory, .mcap or .db3 file")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    parser.add_argument("--loop", action="store_true", help="play again and again until stopped")
    parser.add_argument("--topics", nargs="+", default=None, help="only these topics")
    parser.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="SEC",
        help="wait up to SEC seconds for a subscriber on every topic first",
    )
    parser.add_argument("--delay", type=float, default=0.0, help="seconds to wait before playing")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        sent, damage = play(
            args.bag,
            rate=args.rate,
            loop=args.loop,
            topics=args.topics,
            wait_subscribers=args.wait_for_subscribers,
            start_delay=args.delay,
        )
    except (BagError, ValueError) as exc:
        print(f"play: {exc}", file=sys.stderr)
        return 2
    total = sum(sent.values())
    print(
        f"play: published {total} messages on {len(sent)} topics: "
        + ", ".join(f"{t} {n}" for t, n in sorted(sent.items()))
    )
    if damage is not None:
        print(f"play: error: {damage}", file=sys.stderr)
        return 1
    return 0

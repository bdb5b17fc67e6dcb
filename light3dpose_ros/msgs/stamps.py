"""builtin_interfaces Time / Duration <-> integer nanoseconds: the one rule for every message;
the std_msgs Header carrying a stamp."""

from __future__ import annotations

from typing import Any

from .factory import Make

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time (or Duration): (sec, nanosec) -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def sec_nanosec(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec), nanosec in [0, 1e9) (floor for negative times)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return sec, nanosec


def ns_to_stamp(ns: int, cls: Any) -> Any:
    """Integer nanoseconds -> `cls(sec=, nanosec=)` (an rclpy or a rosbags Time / Duration)."""
    sec, nanosec = sec_nanosec(ns)
    return cls(sec=sec, nanosec=nanosec)


def time_msg(make: Make, ns: int, msgtype: str = "builtin_interfaces/msg/Time") -> Any:
    """Integer nanoseconds as a Time (or Duration) of the factory `make`."""
    return ns_to_stamp(ns, lambda **fields: make(msgtype, **fields))


def header(make: Make, stamp_ns: int, frame_id: str) -> Any:
    """std_msgs/Header of the factory `make` with the stamp and frame."""
    return make("std_msgs/msg/Header", stamp=time_msg(make, stamp_ns), frame_id=frame_id)

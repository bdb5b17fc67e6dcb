"""Message factories: `make(msgtype, **fields) -> message`, so one builder serves every backend.

`rosbags_factory(typestore)` here (bags); the rclpy one (live nodes) is
`ros.messages.rclpy_factory`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

Make = Callable[..., Any]
"""make(msgtype: str, **fields) -> message; msgtype like "geometry_msgs/msg/Point"."""

_NUMPY = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "uint8": np.uint8,
    "int8": np.int8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def rosbags_factory(store: Any) -> Make:
    """Messages of a rosbags Typestore; fields not given get their zero values."""

    def default(node: tuple) -> Any:
        kind, detail = int(node[0]), node[1]
        if kind == 1:  # BASE
            base = detail[0]
            return (
                ""
                if base in ("string", "wstring")
                else False
                if base == "bool"
                else (0.0 if base.startswith("float") else 0)
            )
        if kind == 2:  # NAME
            return make(detail)
        sub, length = detail
        if int(sub[0]) == 1 and sub[1][0] in _NUMPY:
            return np.zeros(length if kind == 3 else 0, dtype=_NUMPY[sub[1][0]])
        return [default(sub) for _ in range(length)] if kind == 3 else []

    def make(msgtype: str, **fields: Any) -> Any:
        values = {}
        for name, node in store.fielddefs[msgtype][1]:
            if name not in fields:
                values[name] = default(node)
                continue
            value = fields[name]
            kind, detail = int(node[0]), node[1]
            if kind in (3, 4) and int(detail[0][0]) == 1 and detail[0][1][0] in _NUMPY:
                value = np.asarray(value, dtype=_NUMPY[detail[0][1][0]])
            values[name] = value
        return store.types[msgtype](**values)

    return make

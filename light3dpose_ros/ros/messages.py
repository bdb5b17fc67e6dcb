"""rclpy messages: the factory that the msgs/ builders take for live messages."""

from __future__ import annotations

import array
import importlib
from typing import Any

import numpy as np

from ..msgs.factory import Make


def rclpy_factory() -> Make:
    """Messages of the installed ROS 2 Python packages (numpy arrays become lists)."""
    cache: dict[str, Any] = {}

    def make(msgtype: str, **fields: Any) -> Any:
        cls = cache.get(msgtype)
        if cls is None:
            pkg, _, name = msgtype.split("/")
            cls = cache[msgtype] = getattr(importlib.import_module(f"{pkg}.msg"), name)
        return cls(**{k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in fields.items()})

    return make


def set_bytes(msg: Any, data: bytes) -> None:
    """A message's uint8[] `data` (array.array('B', bytes) is one memcpy; rclpy checks a list
    element by element)."""
    msg.data = array.array("B", data)

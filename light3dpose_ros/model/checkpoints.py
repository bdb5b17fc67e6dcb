"""torch.load for files from anywhere: tensors and plain containers only, one line when not.

`weights_only=True` refuses a pickle that would build arbitrary Python objects (running code);
torch then explains itself in several lines and advises `weights_only=False`, the unsafe way.
Here a refusal is one line saying what the file is not, naming it.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import torch


class UnreadableCheckpoint(ValueError):
    """A file that is not a plain weights file (refused) or no torch file at all."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return (text.splitlines()[0] if text else type(exc).__name__)[:160]


def load_weights_only(path: str | Path) -> Any:
    """The file's tensors / dicts / lists (torch.load weights_only, on the CPU)."""
    try:
        return torch.load(str(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "weights only" in str(exc).lower() or "weights_only" in str(exc):
            raise UnreadableCheckpoint(
                f"{path}: not a plain weights file (it holds Python objects, which loading "
                "would run); refused for safety"
            ) from exc
        raise UnreadableCheckpoint(f"{path}: not a readable torch checkpoint ({_first_line(exc)})") from exc
    except Exception as exc:  # truncated, not a zip, a directory: many types
        raise UnreadableCheckpoint(f"{path}: not a readable torch checkpoint ({_first_line(exc)})") from exc

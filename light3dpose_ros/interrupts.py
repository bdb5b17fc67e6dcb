"""SIGTERM handled as Ctrl-C is.

`timeout`, systemd, docker and ROS launch stop a process with SIGTERM, whose default action
kills it at once: temporaries stay behind and nothing is said. `handle_sigterm()` makes SIGTERM
raise `Terminated` (a KeyboardInterrupt), so the same cleanup runs as for Ctrl-C; the command
line turns it into one line and rc 143 (128 + 15), as Ctrl-C gives 130.
"""

from __future__ import annotations

import contextlib
import signal
from types import FrameType
from typing import Any


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: stop as Ctrl-C stops, with rc 143."""


SIGTERM_RC = 128 + signal.SIGTERM
SIGINT_RC = 128 + signal.SIGINT


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    # once: a second SIGTERM during the cleanup must not cut the cleanup short
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Terminated()


def handle_sigterm() -> Any:
    """Make SIGTERM raise Terminated in the main thread (no-op elsewhere); returns the handler
    it replaced (for `restore_sigterm`), None where it changed nothing."""
    try:
        return signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: the caller's handling stays
        return None


def restore_sigterm(previous: Any) -> None:
    """Put back what `handle_sigterm` replaced (a caller running commands in its process)."""
    if previous is not None:
        with contextlib.suppress(ValueError):
            signal.signal(signal.SIGTERM, previous)


def stop_rc(exc: KeyboardInterrupt) -> int:
    """The exit status for an interruption: 143 for SIGTERM, 130 for Ctrl-C."""
    return SIGTERM_RC if isinstance(exc, Terminated) else SIGINT_RC


def stop_words(exc: KeyboardInterrupt) -> str:
    """'terminated (SIGTERM)' or 'interrupted (Ctrl-C)'."""
    return "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted (Ctrl-C)"

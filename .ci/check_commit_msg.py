"""Commit-msg hook: refuse a commit whose subject line is 72 characters or longer.

The subject says what the commit does in `area: what` form; details go in the body, after a
blank line. Run by pre-commit (`.pre-commit-config.yaml`) with the message file's path; lines
starting with `#` are git's comments and do not count.
"""
from __future__ import annotations

import sys
from pathlib import Path

MAX_SUBJECT = 71
"""The longest subject accepted, in characters."""


def subject(message: str) -> str:
    """The first line of `message` that is neither blank nor a git comment ("" if none)."""
    for line in message.splitlines():
        if line.strip() and not line.startswith("#"):
            return line.rstrip()
    return ""


def problem(message: str) -> str | None:
    """Why `message` is refused, or None where it is fine."""
    first = subject(message)
    if not first:
        return "the commit message has no subject line"
    if len(first) > MAX_SUBJECT:
        return (f"the subject is {len(first)} characters; keep it under {MAX_SUBJECT + 1} "
                f"and put the details in the body:\n  {first}")
    return None


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: check_commit_msg.py COMMIT_MSG_FILE", file=sys.stderr)
        return 2
    why = problem(Path(argv[0]).read_text(encoding="utf-8", errors="replace"))
    if why:
        print(f"commit refused: {why}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

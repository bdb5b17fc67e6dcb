"""Outputs that never destroy an input and are never left half-written.

Every command writes its output into a temporary name beside the target and renames it into
place only when it is complete (`atomic_output`); a failure removes the temporary. Commands
refuse an output that is one of their inputs (`refuse_same`) before anything is opened.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path


class SameFileError(ValueError):
    """An output path that is (or holds) one of the command's inputs."""


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def refuse_same(output: str | Path, inputs: Iterable[str | Path], what: str = "output") -> None:
    """Raise SameFileError if `output` is an input or a directory holding one."""
    out = Path(output)
    for i in inputs:
        src = Path(i)
        if _same(out, src):
            raise SameFileError(f"{out}: the {what} is the input {src}; refusing to overwrite "
                                "it (choose another output path)")
        if out.is_dir() and src.resolve().is_relative_to(out.resolve()):
            raise SameFileError(f"{out}: the {what} directory holds the input {src}; refusing "
                                "to replace it")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def atomic_output(path: str | Path, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside `path` (same name, in a hidden `.NAME.*.partial`
    directory); on success it replaces `path`, on any exception it is removed.
    `overwrite=False` refuses an existing `path` (FileExistsError) before writing."""
    target = Path(path)
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target}: exists already (pass --overwrite to replace it)")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial",
                                   dir=target.parent))
    tmp = tmpdir / target.name
    try:
        yield tmp
        commit(tmp, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def commit(tmp: Path, target: Path) -> None:
    """Move a finished `tmp` onto `target` (a file atomically; a directory after removing the
    old one)."""
    if tmp.is_dir() and target.exists():
        _remove(target)
    os.replace(tmp, target)


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(text)

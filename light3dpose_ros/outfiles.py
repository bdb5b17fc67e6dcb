"""Outputs that never destroy an input and are never left half-written.

Every command writes its output into a temporary name beside the target and renames it into
place only when it is complete (`atomic_output`); a failure removes the temporary. Commands
refuse an output that resolves to anything they read (`refuse_same`: symlinks, hard links,
`..`, a file inside an input directory) before anything is opened.
"""

from __future__ import annotations

import glob
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path


class SameFileError(ValueError):
    """An output path that is (or holds) one of the command's inputs."""


MAX_FILES_CHECKED = 100_000
"""Files of an input directory compared by inode with an output (a bag, an image folder)."""


def _identity(path: Path) -> tuple[int, int] | None:
    """(device, inode) of the file `path` names after every link, None if there is none (or
    it is a character device)."""
    try:
        st = path.stat()
    except (OSError, ValueError):
        return None
    if stat.S_ISCHR(st.st_mode):  # a terminal, /dev/null: nothing there to overwrite
        return None
    return st.st_dev, st.st_ino


def _files_under(folder: Path) -> Iterator[Path]:
    for k, p in enumerate(folder.rglob("*")):
        if k >= MAX_FILES_CHECKED:
            return
        yield p


def _inputs(inputs: Iterable[str | Path | None]) -> Iterator[Path]:
    for i in inputs:
        if i is None or str(i) in ("", "-"):  # none, or stdin
            continue
        yield Path(i)


def refuse_same(output: str | Path, inputs: Iterable[str | Path | None], what: str = "output") -> None:
    """Raise SameFileError if `output`, followed through symlinks, hard links and `..`, is
    one of the files the command reads: an input file, a file inside an input directory (a bag
    is a directory of files), anywhere inside an input directory, or a directory that holds an
    input. `None`, '' and '-' (stdin) in `inputs` are skipped."""
    out = Path(output)
    out_real, out_id = out.resolve(), _identity(out)
    for src in _inputs(inputs):
        src_real = src.resolve()
        if out_real == src_real or (out_id is not None and out_id == _identity(src)):
            raise SameFileError(
                f"{out}: the {what} is the input {src}; refusing to overwrite it (choose another output path)"
            )
        if src_real.is_dir():
            if out_real.is_relative_to(src_real):
                raise SameFileError(
                    f"{out}: the {what} is inside the input directory {src}; "
                    "refusing to write into an input (choose another output "
                    "path)"
                )
            if out_id is not None:
                for f in _files_under(src_real):
                    if _identity(f) == out_id:
                        raise SameFileError(
                            f"{out}: the {what} is the input file {f} (a link "
                            "to it); refusing to overwrite it (choose another "
                            "output path)"
                        )
        if out_real.is_dir() and src_real.is_relative_to(out_real):
            raise SameFileError(f"{out}: the {what} directory holds the input {src}; refusing to replace it")


_PENDING: set[Path] = set()
"""Outputs this process made temporaries for (`temp_dir_beside`), for `remove_leftovers`."""


def temp_dir_beside(target: Path) -> Path:
    """A new hidden `.NAME.<pid>.XXXX.partial` directory beside `target` for its temporary
    (the pid lets `remove_leftovers` find this process's own, never another's)."""
    _PENDING.add(target)
    return Path(
        tempfile.mkdtemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".partial", dir=target.parent)
    )


def remove_leftovers() -> None:
    """Remove the temporaries of this process still beside its outputs: what a signal
    arriving between creating one and the code that removes it leaves (cli.main calls it when
    a command is interrupted or fails)."""
    for target in list(_PENDING):
        try:
            for p in target.parent.glob(f".{glob.escape(target.name)}.{os.getpid()}.*.partial"):
                _remove(p)
        except OSError:
            pass


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def atomic_output(
    path: str | Path, overwrite: bool = True, keep_on_interrupt: bool = False
) -> Iterator[Path]:
    """Yield a temporary path beside `path` (same name, in a hidden `.NAME.<pid>.*.partial`
    directory); on success it replaces `path`, on any exception it is removed.
    `overwrite=False` refuses an existing `path` (FileExistsError) before writing;
    `keep_on_interrupt`: Ctrl-C / SIGTERM still moves what was written into place (an output
    of complete records, such as lift's lines), then goes on to the caller."""
    target = Path(path)
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target}: exists already (pass --overwrite to replace it)")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = temp_dir_beside(target)
    tmp = tmpdir / target.name
    try:
        try:
            yield tmp
        except KeyboardInterrupt:
            if keep_on_interrupt and tmp.exists():
                commit(tmp, target)
            raise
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


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)

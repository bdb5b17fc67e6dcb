"""Writing bags: a single MCAP file (the `mcap` library) or a rosbag2 directory (rosbags).

Both carry ros2msg schemas and CDR messages, so Foxglove, rosbags, the `mcap` tools and
`ros2 bag` read them. The bag is written under a temporary name beside `path` and renamed into
place when `close()` has finalized it (summary, index, footer; metadata.yaml for directories):
an existing bag is replaced only by a complete one. Used as a context manager, a failure in the
code writing into it leaves no output (`keep_on_interrupt`: Ctrl-C keeps what was written, as
a finalized bag).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer

from ..outfiles import commit, temp_dir_beside
from .msgtypes import msgdef, serialize, typestore

LIBRARY = "light3dpose"
STORAGES = ("mcap", "sqlite3")


class BagWriteError(RuntimeError):
    """The output cannot be created (exists, bad storage name, unknown type)."""


class BagWriter:
    """`add_topic` then `write` / `write_msg`; `path` ending in .mcap = one MCAP file, else a
    rosbag2 directory with `storage` ("mcap" or "sqlite3")."""

    def __init__(
        self,
        path: str | Path,
        storage: str = "mcap",
        overwrite: bool = False,
        chunk_size: int = 1 << 20,
        keep_on_interrupt: bool = False,
    ) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagWriteError(
                f"{self.path}: unknown storage {storage!r}; expected one of {', '.join(STORAGES)}"
            )
        self.single_file = self.path.suffix == ".mcap"
        if self.path.exists() and not overwrite:
            raise BagWriteError(f"{self.path}: exists already (pass --overwrite to replace it)")
        self.keep_on_interrupt = keep_on_interrupt
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = temp_dir_beside(self.path)
        self._tmp = self._tmpdir / self.path.name
        self._topics: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        try:
            self._open(storage, chunk_size)
        except BaseException:  # also Ctrl-C / SIGTERM: no temporary left behind
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            raise

    def _open(self, storage: str, chunk_size: int) -> None:
        if self.single_file:
            from mcap.writer import CompressionType, Writer

            self._stream = self._tmp.open("wb")
            self._mcap = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.LZ4)
            self._mcap.start(profile="ros2", library=LIBRARY)
            self._schemas: dict[str, int] = {}
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self._bag = Rosbag2Writer(self._tmp, version=9, storage_plugin=plugin)
            self._bag.open()

    # --- topics ---------------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, definition: tuple[str, str] | None = None) -> None:
        """Declare `topic`; `definition` = (format, text) copies a bag's own schema as it is."""
        if topic in self._topics:
            if self._types[topic] != msgtype:
                raise BagWriteError(
                    f"{self.path}: topic {topic!r} added as {self._types[topic]} and {msgtype}"
                )
            return
        if definition is None:
            if msgtype not in typestore().types:
                raise BagWriteError(f"{self.path}: unknown message type {msgtype!r}")
            definition = ("ros2msg", msgdef(msgtype))
        fmt, text = definition
        if self.single_file:
            if msgtype not in self._schemas:
                self._schemas[msgtype] = self._mcap.register_schema(
                    name=msgtype, encoding=fmt or "ros2msg", data=text.encode()
                )
            self._topics[topic] = self._mcap.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[msgtype]
            )
        else:
            if msgtype in typestore().types:
                self._topics[topic] = self._bag.add_connection(topic, msgtype, typestore=typestore())
            else:
                self._topics[topic] = self._bag.add_connection(
                    topic, msgtype, msgdef=text, rihs01="RIHS01_" + "0" * 64
                )
        self._types[topic] = msgtype
        self.counts[topic] = 0

    # --- messages -------------------------------------------------------------------------------
    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        """Write CDR bytes on a declared topic."""
        handle = self._topics[topic]
        if self.single_file:
            self._mcap.add_message(
                channel_id=handle,
                log_time=int(log_time_ns),
                data=bytes(data),
                publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                sequence=self.counts[topic],
            )
        else:
            self._bag.write(handle, int(log_time_ns), bytes(data))
        self.counts[topic] += 1

    def write_msg(self, topic: str, log_time_ns: int, msg: Any) -> None:
        """Serialize a rosbags-typed message (the topic's type) and write it."""
        self.write(topic, log_time_ns, serialize(msg, self._types[topic]))

    # --- finalize -------------------------------------------------------------------------------
    def close(self, keep: bool = True) -> None:
        """Finalize the bag and move it onto `path` (`keep=False`: discard it)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.single_file:
                try:
                    self._mcap.finish()
                finally:
                    self._stream.close()
            else:
                self._bag.close()
            if keep:
                commit(self._tmp, self.path)
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        self.close(
            keep=exc_type is None or (self.keep_on_interrupt and issubclass(exc_type, KeyboardInterrupt))
        )

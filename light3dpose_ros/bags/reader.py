"""Reading rosbag2 bags with rosbags: a directory with metadata.yaml, a single .mcap or .db3.

A damaged bag never raises half-way: iteration stops at the damage, `BagReader.damage` says
where and why, and everything before it has been delivered. An MCAP whose footer or index is
gone (a recording that was killed, a file cut short in a copy) is read by scanning its records
from the start with the `mcap` library, up to the last complete chunk.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import yaml
from rosbags.rosbag2 import Reader

from ..textfiles import load_yaml_unique
from .msgtypes import register_msgdef

LOG = logging.getLogger(__name__)
STORAGE_SUFFIXES = (".mcap", ".db3")


class BagError(RuntimeError):
    """A bag that cannot be opened or lacks what was asked for; the message names the bag."""


@dataclass(frozen=True)
class RawMessage:
    """One serialized message as stored: CDR bytes and the bag's receive (log) time."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


@dataclass
class BagDamage:
    """Where reading stopped in a damaged bag."""

    file: Path
    reason: str
    messages_read: int
    last_log_time_ns: int | None
    good_bytes: int | None = None  # the file is intact up to this offset (MCAP scan)
    size: int | None = None

    def __str__(self) -> str:
        where = (
            f"intact up to byte {self.good_bytes} of {self.size}"
            if self.good_bytes is not None and self.size is not None
            else ""
        )
        last = (
            "no message before it"
            if self.last_log_time_ns is None
            else f"last good message at t = {self.last_log_time_ns / 1e9:.6f} s"
        )
        parts = [p for p in (where, f"{self.messages_read} messages read", last) if p]
        return f"{self.file}: damaged bag ({self.reason}); stopped reading: {', '.join(parts)}"


def _storage_files(path: Path) -> tuple[Path, list[Path], bool]:
    """(what to open, its storage files, has metadata.yaml) for a bag path."""
    if not path.exists():
        raise BagError(
            f"{path}: no such bag (expected a rosbag2 directory with metadata.yaml, a .mcap or a .db3 file)"
        )
    if path.is_file():
        if path.suffix not in STORAGE_SUFFIXES:
            raise BagError(f"{path}: not a bag file (expected .mcap or .db3, or a rosbag2 directory)")
        return path, [path], False
    meta = path / "metadata.yaml"
    if meta.is_file():
        files: list[Path] = []
        try:
            info = (load_yaml_unique(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
            files = [path / p for p in info.get("relative_file_paths", [])]
        except (yaml.YAMLError, AttributeError):
            pass
        files = files or sorted(p for p in path.iterdir() if p.suffix in STORAGE_SUFFIXES)
        return path, files, True
    found = sorted(p for p in path.iterdir() if p.suffix in STORAGE_SUFFIXES)
    if len(found) == 1:
        LOG.warning(
            "%s: no metadata.yaml (an interrupted recording?); reading %s directly", path, found[0].name
        )
        return found[0], found, False
    raise BagError(
        f"{path}: not a rosbag2 directory: no metadata.yaml and "
        f"{'no' if not found else len(found)} .mcap/.db3 files "
        f"{[p.name for p in found] if found else ''}".rstrip()
    )


class BagReader:
    """Topics and raw messages of one bag, in log-time order; see the module docstring."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.damage: BagDamage | None = None
        self._reader: Reader | None = None
        self._scan: _McapScan | None = None
        target, self.files, _ = _storage_files(self.path)
        try:
            reader = Reader(target)
            reader.open()
            self._reader = reader
        except Exception as exc:  # rosbags raises many kinds (TypeError on an 8-byte MCAP)
            mcaps = [f for f in self.files if f.suffix == ".mcap" and f.is_file()]
            if not mcaps or len(mcaps) != len(self.files):
                hint = (
                    "; sqlite3 cannot read a .db3 that is cut short or corrupt (MCAP storage "
                    "is readable up to the damage)"
                    if any(f.suffix == ".db3" for f in self.files)
                    else ""
                )
                raise BagError(f"{self.path}: cannot open bag: {type(exc).__name__}: {exc}{hint}") from exc
            LOG.warning(
                "%s: cannot use the bag's index (%s); scanning its records from the start", self.path, exc
            )
            self._scan = _McapScan(mcaps)
            self.damage = self._scan.damage
        self.topics: dict[str, str] = {}  # topic -> msgtype
        self.counts: dict[str, int] = {}  # topic -> message count (as far as known)
        if self._reader is not None:
            for topic, info in self._reader.topics.items():
                self.topics[topic] = info.msgtype or ""
                self.counts[topic] = info.msgcount
                fmt = getattr(info.msgdef.format, "name", "").lower()
                register_msgdef(info.msgtype or "", {"msg": "ros2msg"}.get(fmt, fmt), info.msgdef.data)
        else:
            assert self._scan is not None
            for topic, (msgtype, fmt, text) in self._scan.topics.items():
                self.topics[topic] = msgtype
                self.counts[topic] = self._scan.counts.get(topic, 0)
                register_msgdef(msgtype, fmt, text)

    # --- context manager ------------------------------------------------------------------------
    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        if self._reader is not None and self._reader.is_open:
            self._reader.close()

    # --- reading --------------------------------------------------------------------------------
    @property
    def recovered(self) -> bool:
        """True when the bag is read by scanning (its index or footer is unusable)."""
        return self._scan is not None

    @property
    def start_time(self) -> int:
        """Log time (ns) of the bag's first message, 0 if unknown."""
        if self._reader is not None and self._reader.message_count:
            return int(self._reader.start_time)
        return self._scan.first_time if self._scan is not None else 0

    def count(self, topics: Iterable[str]) -> int:
        return sum(self.counts.get(t, 0) for t in topics)

    def describe_topics(self) -> str:
        """The bag's topics, one per line, for error messages."""
        if not self.topics:
            return "  (no topics)"
        return "\n".join(
            f"  {t} ({self.topics[t]}, {self.counts.get(t, 0)} msgs)" for t in sorted(self.topics)
        )

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Raw messages of `topics` (all if None); stops at damage and sets `self.damage`."""
        wanted = set(self.topics if topics is None else topics)
        unknown = sorted(wanted - set(self.topics))
        if unknown:
            raise BagError(
                f"{self.path}: topic(s) {unknown} not in the bag; it has:\n{self.describe_topics()}"
            )
        if self._scan is not None:
            yield from self._scan.messages(wanted)
            self.damage = self._scan.damage
            return
        assert self._reader is not None
        conns = [c for c in self._reader.connections if c.topic in wanted]
        count, last = 0, None
        try:
            for conn, stamp, data in self._reader.messages(connections=conns):
                count, last = count + 1, stamp
                yield RawMessage(conn.topic, conn.msgtype, int(stamp), bytes(data))
        except Exception as exc:  # any damage (sqlite3/apsw errors on a corrupt page, bad CDR)
            self.damage = BagDamage(
                self.files[0] if len(self.files) == 1 else self.path,
                f"{type(exc).__name__}: {exc}",
                count,
                last,
            )
            LOG.error("%s", self.damage)


class _McapScan:
    """Sequential record scan of MCAP files (no index needed), stopping at the first damage."""

    def __init__(self, files: list[Path]) -> None:
        self.files = files
        self.topics: dict[str, tuple[str, str, str]] = {}  # topic -> (msgtype, fmt, text)
        self.counts: dict[str, int] = {}
        self.damage: BagDamage | None = None
        self.first_time = 0
        for _ in self._records(set(), count_only=True):
            pass

    def messages(self, wanted: set[str]) -> Iterator[RawMessage]:
        yield from self._records(wanted, count_only=False)

    def _records(self, wanted: set[str], count_only: bool) -> Iterator[RawMessage]:
        from mcap.exceptions import EndOfFile
        from mcap.records import Channel, Message, Schema

        count, last = 0, None
        for file in self.files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, tuple[str, str]] = {}
            size = file.stat().st_size
            good = 0
            with file.open("rb") as stream:
                try:
                    for record in _mcap_records(stream):
                        good = _tell(stream)
                        if isinstance(record, Schema):
                            schemas[record.id] = record
                        elif isinstance(record, Channel):
                            schema = schemas.get(record.schema_id)
                            msgtype = schema.name if schema else ""
                            channels[record.id] = (record.topic, msgtype)
                            if count_only and record.topic not in self.topics:
                                self.topics[record.topic] = (
                                    msgtype,
                                    schema.encoding if schema else "",
                                    schema.data.decode("utf-8", "replace") if schema else "",
                                )
                        elif isinstance(record, Message):
                            topic, msgtype = channels.get(record.channel_id, ("", ""))
                            if not topic:
                                continue
                            count, last = count + 1, record.log_time
                            if count_only:
                                self.counts[topic] = self.counts.get(topic, 0) + 1
                                if count == 1:
                                    self.first_time = int(record.log_time)
                            elif topic in wanted:
                                yield RawMessage(topic, msgtype, int(record.log_time), bytes(record.data))
                except EndOfFile:
                    reason = "cut short: the file ends inside a record"
                except Exception as exc:  # any other damage: bad CRC, garbage lengths, records
                    reason = f"{type(exc).__name__}: {exc}".rstrip(": ")
                else:
                    continue  # this file is intact: on to the next
            self.damage = BagDamage(file, reason, count, last, good, size)
            if not count_only:
                LOG.error("%s", self.damage)
            return


def _mcap_records(stream: BinaryIO) -> Iterator[Any]:
    """Top-level records of an MCAP stream, chunks' records inline, every CRC checked (a chunk
    is delivered only whole and intact)."""
    from mcap.stream_reader import StreamReader

    return StreamReader(stream, validate_crcs=True).records


def _tell(stream: BinaryIO) -> int:
    try:
        return stream.tell()
    except (OSError, ValueError):
        return -1

"""Read, inspect and recover rosbag2 MCAP bags, finished or not.

A bag is a rosbag2 directory (``metadata.yaml`` and one or more ``.mcap``
files) as written by the recorder node, or a bare ``.mcap`` file. The reader
walks the MCAP records itself instead of trusting the summary section, so a bag
whose recorder was killed (no ``metadata.yaml``, no footer, a half-written last
chunk) is read up to its last complete chunk and reported as truncated; MCAP
chunks are self-contained, which is what makes that possible.

Reading needs no rclpy: messages are deserialised with the ``rosbags``
typestore of ROS 2 Jazzy. Replaying a bag over ROS is :mod:`kneesim.ros_tools.bag_play`.
"""

from __future__ import annotations

import argparse
import mmap
import struct
import sys
import time
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import lz4.frame
import yaml
from backports import zstd  # both codecs come with rosbags (and mcap)
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_typestore

MCAP_MAGIC = b"\x89MCAP0\r\n"
# MCAP opcodes (https://mcap.dev/spec).
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _DATA_END, _FOOTER = 0x03, 0x04, 0x05, 0x06, 0x0F, 0x02
_RECORD_HEAD = struct.Struct("<BQ")
_RECORD_NAMES = {0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message",
                 0x06: "chunk", 0x07: "message index", 0x08: "chunk index", 0x0B: "statistics",
                 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", 0x0F: "data end"}
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc


class BagError(Exception):
    """A bag that cannot be read at all (missing, not MCAP, corrupt header)."""


class RawMessage(NamedTuple):
    """One recorded message, still CDR-serialised."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


@dataclass
class TopicInfo:
    """What a bag holds on one topic."""

    name: str
    msgtype: str
    count: int = 0
    offered_qos: str = ""  # the rosbag2 YAML list of the publishers' QoS profiles


@dataclass
class BagInfo:
    """Summary of a bag from a full pass over its readable records.

    Attributes
    ----------
    complete : bool
        ``metadata.yaml`` present and every MCAP file ends with its footer.
    problems : list of str
        Why the bag is not complete (empty when it is).
    start_ns, end_ns : int
        First and last log time [ns since the epoch]; 0 for an empty bag.
    """

    path: Path
    files: list[Path]
    complete: bool
    problems: list[str]
    topics: dict[str, TopicInfo]
    start_ns: int = 0
    end_ns: int = 0
    metadata_counts: dict[str, int] | None = field(default=None, repr=False)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


def mcap_files(path: str | Path) -> tuple[Path, list[Path], dict[str, Any] | None]:
    """The bag directory, its MCAP files in order and its parsed metadata (None if missing).

    Raises
    ------
    BagError
        The path does not exist, holds no ``.mcap`` file, or ``metadata.yaml`` is unreadable.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_file():
        return path.parent, [path], None
    meta_path = path / "metadata.yaml"
    metadata = None
    if meta_path.exists():
        try:
            metadata = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
            files = [path / name for name in metadata["relative_file_paths"]]
        except (yaml.YAMLError, KeyError, TypeError) as error:
            raise BagError(f"{meta_path}: not a rosbag2 metadata file ({error})") from None
        missing = [f.name for f in files if not f.exists()]
        if missing:
            raise BagError(f"{path}: metadata.yaml lists missing files {missing}")
    else:
        files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path}: no .mcap file in the bag")
    return path, files, metadata


class _Scan:
    """A pass over the records of MCAP files; remembers channels and what went wrong."""

    def __init__(self, files: list[Path]) -> None:
        self.files = files
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str, str]] = {}  # id -> topic, msgtype, offered qos
        self.problems: list[str] = []

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """``(channel id, log time ns, data)`` of every message in complete chunks, file order."""
        for index, path in enumerate(self.files):
            # Channel ids are per file; a split bag restarts them.
            if index:
                self.channels.clear()
                self.schemas.clear()
            yield from self._file(path)

    def _file(self, path: Path) -> Iterator[tuple[int, int, bytes]]:
        with path.open("rb") as file:
            if path.stat().st_size < len(MCAP_MAGIC) or file.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f"{path}: not an MCAP file (no MCAP magic at its start)")
            # Mapped, not read: a bag can be larger than memory.
            with mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ) as data:
                yield from self._walk(path, data)

    def _walk(self, path: Path, data: mmap.mmap) -> Iterator[tuple[int, int, bytes]]:
        offset = len(MCAP_MAGIC)
        while True:
            if offset == len(data):
                self.problems.append(f"{path.name}: ends at byte {offset} without the MCAP footer "
                                     "(recorder did not finish)")
                return
            if offset + _RECORD_HEAD.size > len(data):
                self.problems.append(f"{path.name}: cut inside a record header at byte {offset}")
                return
            opcode, length = _RECORD_HEAD.unpack_from(data, offset)
            body_start = offset + _RECORD_HEAD.size
            if body_start + length > len(data):
                self.problems.append(f"{path.name}: {_record_name(opcode)} record at byte {offset} needs "
                                     f"{length} bytes, {len(data) - body_start} left (cut while writing)")
                return
            body = data[body_start:body_start + length]
            offset = body_start + length
            try:
                if opcode == _FOOTER:
                    return
                if opcode == _CHUNK:
                    yield from self._records(self._chunk_records(body))
                elif opcode in (_SCHEMA, _CHANNEL, _MESSAGE):
                    yield from self._records(body, top_level=(opcode, length))
            except (struct.error, UnicodeDecodeError, ValueError, zlib.error) as error:
                self.problems.append(f"{path.name}: corrupt {_record_name(opcode)} record at byte "
                                     f"{offset - length - _RECORD_HEAD.size}: {error}")
                return

    @staticmethod
    def _chunk_records(body: bytes) -> bytes:
        _, _, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
        pos = _CHUNK_HEAD.size
        (n,) = struct.unpack_from("<I", body, pos)
        compression = body[pos + 4:pos + 4 + n].decode()
        pos += 4 + n
        (n,) = struct.unpack_from("<Q", body, pos)
        records = body[pos + 8:pos + 8 + n]
        if compression == "zstd":
            records = zstd.decompress(records)
        elif compression == "lz4":
            records = lz4.frame.decompress(records)
        elif compression:
            raise ValueError(f"unsupported chunk compression {compression!r}")
        if len(records) != size:
            raise ValueError(f"chunk holds {len(records)} bytes, its header says {size}")
        if crc and zlib.crc32(records) != crc:
            raise ValueError("chunk CRC mismatch")
        return records

    def _records(self, data: bytes, top_level: tuple[int, int] | None = None
                 ) -> Iterator[tuple[int, int, bytes]]:
        """Parse a run of records (a chunk's content), or one top-level record body."""
        items = [(top_level[0], 0, len(data))] if top_level is not None else self._split(data)
        for opcode, start, end in items:
            if opcode == _MESSAGE:
                channel, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, start)
                if channel not in self.channels:
                    raise ValueError(f"message on undeclared channel {channel}")
                yield channel, log_time, data[start + _MESSAGE_HEAD.size:end]
            elif opcode == _SCHEMA:
                (sid,) = struct.unpack_from("<H", data, start)
                name, _ = _string(data, start + 2)
                self.schemas[sid] = name
            elif opcode == _CHANNEL:
                cid, sid = struct.unpack_from("<HH", data, start)
                topic, pos = _string(data, start + 4)
                _, pos = _string(data, pos)  # message encoding, always cdr here
                self.channels[cid] = (topic, self.schemas.get(sid, ""), _metadata(data, pos, end).get(
                    "offered_qos_profiles", ""))

    @staticmethod
    def _split(data: bytes) -> list[tuple[int, int, int]]:
        items, pos = [], 0
        while pos < len(data):
            opcode, length = _RECORD_HEAD.unpack_from(data, pos)
            start = pos + _RECORD_HEAD.size
            if start + length > len(data):
                raise ValueError("record overruns its chunk")
            items.append((opcode, start, start + length))
            pos = start + length
        return items


def _record_name(opcode: int) -> str:
    return _RECORD_NAMES.get(opcode, f"0x{opcode:02x}")


def _string(data: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", data, pos)
    return data[pos + 4:pos + 4 + n].decode(), pos + 4 + n


def _metadata(data: bytes, pos: int, end: int) -> dict[str, str]:
    (n,) = struct.unpack_from("<I", data, pos)
    pos, stop, out = pos + 4, pos + 4 + n, {}
    while pos < min(stop, end):
        key, pos = _string(data, pos)
        value, pos = _string(data, pos)
        out[key] = value
    return out


def read_raw(bag: str | Path, topics: Iterable[str] | None = None,
             problems: list[str] | None = None) -> Iterator[RawMessage]:
    """Every readable message of a bag, serialised, in recording order.

    Parameters
    ----------
    bag : path
        Bag directory or ``.mcap`` file.
    topics : iterable of str, optional
        Only these topics (default: all).
    problems : list, optional
        Filled with the reasons the bag is truncated or corrupt, once the
        iteration is done; a truncated bag is read up to its last complete chunk.
    """
    _, files, _ = mcap_files(bag)
    wanted = None if topics is None else set(topics)
    scan = _Scan(files)
    for channel, log_time, data in scan.messages():
        topic, msgtype, _ = scan.channels[channel]
        if wanted is None or topic in wanted:
            yield RawMessage(topic, msgtype, log_time, data)
    if problems is not None:
        problems.extend(scan.problems)


def read_messages(bag: str | Path, topics: Iterable[str] | None = None,
                  problems: list[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """``(topic, log time [ns], message)`` of every readable message, deserialised.

    Messages are ``rosbags`` dataclasses with the ROS field names (arrays as
    numpy arrays); the sample time of stamped messages is in ``msg.header.stamp``.
    See :func:`read_raw` for the parameters.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    for raw in read_raw(bag, topics, problems):
        if raw.msgtype not in store.types:
            raise BagError(f"{raw.topic}: type {raw.msgtype} is unknown to the ROS 2 Jazzy typestore")
        yield raw.topic, raw.log_time_ns, store.deserialize_cdr(raw.data, raw.msgtype)


def info(bag: str | Path) -> BagInfo:
    """Summarise a bag: topics, types, counts, time span, and whether it is complete."""
    path, files, metadata = mcap_files(bag)
    scan = _Scan(files)
    topics: dict[str, TopicInfo] = {}
    start = end = 0
    for channel, log_time, _ in scan.messages():
        topic, msgtype, qos = scan.channels[channel]
        entry = topics.get(topic)
        if entry is None:
            entry = topics[topic] = TopicInfo(topic, msgtype, 0, qos)
        entry.count += 1
        start = log_time if not start else min(start, log_time)
        end = max(end, log_time)
    # Channels declared without messages are topics too (a latched topic never published).
    for topic, msgtype, qos in scan.channels.values():
        topics.setdefault(topic, TopicInfo(topic, msgtype, 0, qos))
    problems = list(scan.problems)
    counts = None
    if metadata is None and Path(bag).is_dir():
        problems.insert(0, "metadata.yaml is missing (recorder did not finish)")
    if metadata is not None:
        counts = {t["topic_metadata"]["name"]: t["message_count"]
                  for t in metadata["topics_with_message_count"]}
        for name, count in counts.items():
            have = topics[name].count if name in topics else 0
            if have != count:
                problems.append(f"{name}: metadata.yaml says {count} messages, {have} readable")
    return BagInfo(path, files, not problems, problems, dict(sorted(topics.items())), start, end, counts)


def format_size(n_bytes: int) -> str:
    """A size as ``ros2 bag info`` writes it: binary units (1 MiB = 1024**2 B), two decimals."""
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.2f} {unit}"
    return f"{n_bytes} B"


def bag_size(files: Iterable[Path]) -> int:
    """What the bag takes on disk [B]: the sum of its MCAP files' sizes."""
    return sum(f.stat().st_size for f in files)


def format_info(summary: BagInfo) -> str:
    """The text of ``kneesim bag info``."""
    lines = [f"bag:       {summary.path}",
             f"files:     {', '.join(f.name for f in summary.files)}",
             f"bag size:  {format_size(bag_size(summary.files))}"]
    if summary.complete:
        lines.append("status:    complete")
    else:
        lines.append(f"status:    TRUNCATED / unfinished; {summary.message_count} messages readable "
                     "(up to the last complete chunk)")
        lines += [f"           - {p}" for p in summary.problems]
    if summary.message_count:
        start = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(summary.start_ns * 1e-9))
        lines.append(f"start:     {start} UTC ({summary.start_ns * 1e-9:.3f} s)")
    lines.append(f"duration:  {summary.duration_s:.3f} s")
    lines.append(f"messages:  {summary.message_count}")
    width = max((len(t) for t in summary.topics), default=5)
    lines.append(f"topics:    {len(summary.topics)}")
    for topic in summary.topics.values():
        rate = topic.count / summary.duration_s if summary.duration_s > 0 else 0.0
        lines.append(f"  {topic.name:<{width}}  {topic.msgtype:<38} {topic.count:>9} msgs {rate:9.1f} Hz")
    return "\n".join(lines)


@dataclass
class RecoverResult:
    """What :func:`recover` did: messages rewritten per topic, and the original files' new names."""

    path: Path
    counts: dict[str, int]
    kept: list[Path]
    problems: list[str]


def _readable_records(file: Path, problems: list[str]) -> Iterator[Any]:
    """The records of an MCAP file up to where it is cut or damaged, chunks decompressed (mcap's reader)."""
    with file.open("rb") as stream:
        try:
            yield from StreamReader(stream, emit_chunks=False, validate_crcs=True).records
        except (McapError, EOFError, struct.error, ValueError, zlib.error, RuntimeError) as error:
            problems.append(f"{file.name}: read up to offset {stream.tell()} ({type(error).__name__}: {error})")


def recover(bag: str | Path) -> RecoverResult:
    """Rewrite a truncated bag (a recorder killed) as a complete one, as ``ros2 bag reindex`` does.

    Every message that reached the disk in a complete chunk is read with
    ``mcap``'s stream reader (which stops where the file is cut) and written
    again with ``rosbags``' writer, which adds the MCAP summary and footer and
    ``metadata.yaml``; then ``mcap``'s indexed reader, ``rosbags`` and
    ``ros2 bag`` read the bag. The original files are kept beside it, renamed
    ``*.mcap.truncated``. A complete bag is left as it is.

    Raises
    ------
    BagError
        The bag is unreadable, or a bare ``.mcap`` file (a rosbag2 directory is needed).
    """
    path, files, _ = mcap_files(bag)
    if Path(bag).is_file():
        raise BagError(f"{bag}: recover needs the bag directory")
    if info(path).complete:
        return RecoverResult(path, {}, [], [])
    store = get_typestore(Stores.ROS2_JAZZY)
    staging = path.parent / f".{path.name}.recovering"
    if staging.exists():
        raise BagError(f"{staging} exists: a recovery was interrupted; remove it and try again")
    staging.mkdir()
    counts: dict[str, int] = {}
    problems: list[str] = []
    writer = Writer(staging / path.name, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        for file in files:
            schemas: dict[int, str] = {}
            connections: dict[int, Any] = {}
            for record in _readable_records(file, problems):
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    qos = record.metadata.get("offered_qos_profiles", "")
                    connections[record.id] = writer.add_connection(
                        record.topic, schemas[record.schema_id], typestore=store,
                        offered_qos_profiles=parse_qos(qos) if qos else [])
                elif isinstance(record, Message):
                    connection = connections[record.channel_id]
                    writer.write(connection, record.log_time, record.data)
                    counts[connection.topic] = counts.get(connection.topic, 0) + 1
    finally:
        writer.close()
    kept = []
    for file in files:
        kept.append(file.with_name(file.name + ".truncated"))
        file.rename(kept[-1])
    for new in (staging / path.name).iterdir():
        new.replace(path / new.name)
    (staging / path.name).rmdir()
    staging.rmdir()
    return RecoverResult(path, counts, kept, problems)


def main_recover(bag: str) -> int:
    """``kneesim bag recover BAG``: 0 recovered (or complete already), 2 unreadable."""
    try:
        result = recover(bag)
    except BagError as error:
        print(f"kneesim bag recover: {error}", file=sys.stderr)
        return 2
    if not result.kept:
        print(f"{result.path}: complete already, nothing to recover")
        return 0
    for problem in result.problems:
        print(f"  where the original ends: {problem}")
    print(f"{result.path}: rewrote {sum(result.counts.values())} messages on {len(result.counts)} topics "
          f"with summary and metadata.yaml; originals kept as "
          + ", ".join(f.name for f in result.kept))
    for name, count in sorted(result.counts.items()):
        print(f"  {name}: {count}")
    return 0


def main_info(bag: str) -> int:
    """``kneesim bag info BAG``: 0 complete, 1 truncated, 2 unreadable."""
    try:
        summary = info(bag)
    except BagError as error:
        print(f"kneesim bag info: {error}", file=sys.stderr)
        return 2
    print(format_info(summary))
    return 0 if summary.complete else 1


def info_command(args: argparse.Namespace) -> int:
    """``kneesim bag info BAG``: 0 complete, 1 truncated, 2 unreadable."""
    return main_info(args.bag)


def recover_command(args: argparse.Namespace) -> int:
    """``kneesim bag recover BAG``: 0 recovered (or complete already), 2 unreadable."""
    return main_recover(args.bag)

"""MCAP files in the ROS 2 profile, the way ``ros2 bag record -s mcap`` writes them (no rclpy here).

A recording has profile ``ros2``; each topic is a channel with message encoding ``cdr`` and a
schema of encoding ``ros2msg`` named like ``sensor_msgs/msg/Image``, whose text is the type's
``.msg`` definition followed by the definitions of every type it uses, each after a
``====...====`` line and ``MSG: pkg/Type``. Payloads are the CDR bytes exactly as they travelled
on the wire, so Foxglove, ``ros2 bag`` and ``mcap_ros2`` can decode them.

Crash safety: messages go into chunks (compressed, ``chunk_size`` bytes at most); a chunk is
written and the file flushed to the operating system as soon as it is closed, and
:meth:`RecordingWriter.flush` closes the open chunk early (the recorder does that on a timer).
After a SIGKILL the file lacks only its summary and footer: every closed chunk is intact and
:func:`iter_records` reads them, stopping cleanly at the truncated tail.
"""
from __future__ import annotations

import importlib
import os
import re
import struct
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import IO, Iterator

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer
from rosidl_adapter.parser import parse_message_string

#: The line that separates the definitions of dependent types in a ``ros2msg`` schema.
DEFINITION_SEPARATOR = "=" * 80
#: Compression names accepted on the command line.
COMPRESSIONS: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
#: Channel metadata key that keeps the durability the publisher offered (for replay).
DURABILITY_KEY = "icl_durability"
#: ROS 2 package names (REP 144) and message type names: nothing else is looked up or imported.
_PACKAGE_NAME = re.compile(r"[a-z][a-z0-9_]*")
_TYPE_NAME = re.compile(r"[A-Z][A-Za-z0-9]*")


def _interface_share_dirs() -> list[Path]:
    """Where ``<pkg>/msg/<Type>.msg`` files live: every AMENT_PREFIX_PATH entry, then this prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return [Path(prefix) / "share" for prefix in [*prefixes, sys.prefix]]


def split_type_name(type_name: str) -> tuple[str, str]:
    """``"sensor_msgs/msg/Image"`` (or ``"sensor_msgs/Image"``) -> ``("sensor_msgs", "Image")``;
    the package must be a ROS package name (REP 144) and the type a message name."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not _PACKAGE_NAME.fullmatch(parts[0]) or not _TYPE_NAME.fullmatch(parts[1]):
        raise ValueError(f"not a ROS 2 message type name: {type_name[:200]!r} (expected 'pkg/msg/Type')")
    return parts[0], parts[1]


def message_package_share(package: str) -> Path | None:
    """The share folder of ``package`` if it is an installed ROS message package: registered in the
    ament resource index (``share/ament_index/resource_index/packages/<package>``) of a prefix of
    :func:`_interface_share_dirs` whose ``share/<package>/msg`` is a folder; else None."""
    for share in _interface_share_dirs():
        registered = (share / "ament_index" / "resource_index" / "packages" / package).is_file()
        if registered and (share / package / "msg").is_dir():
            return share / package
    return None


def message_class(type_name: str) -> type:
    """The Python class of ``type_name`` (``pkg/msg/Type``), e.g. ``sensor_msgs.msg.Image``.

    A recording (or a stranger's topic) names the type, so nothing is imported unless ``pkg`` is
    an installed ROS message package (:func:`message_package_share`); anything else is a
    ValueError naming the type.
    """
    package, type_short = split_type_name(type_name)
    if message_package_share(package) is None:
        searched = ", ".join(str(share) for share in _interface_share_dirs())
        raise ValueError(f"message type {type_name[:200]!r} refused: its package is not an installed ROS message "
                         f"package (none with share/<package>/msg in the ament index under {searched}); "
                         "nothing was imported")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), type_short)
    except (ImportError, AttributeError) as error:
        raise ValueError(f"message type {type_name[:200]!r} is not installed ({error})") from error


@lru_cache(maxsize=None)
def _msg_file_text(package: str, type_short: str) -> str:
    for share in _interface_share_dirs():
        path = share / package / "msg" / f"{type_short}.msg"
        if path.is_file():
            return path.read_text()
    searched = ", ".join(str(share) for share in _interface_share_dirs())
    raise FileNotFoundError(f"no definition of message type {package}/msg/{type_short} under {searched}")


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name``: its .msg text plus all its dependencies'."""
    package, type_short = split_type_name(type_name)
    blocks = [_msg_file_text(package, type_short)]
    seen = {(package, type_short)}
    pending = [(package, type_short)]
    while pending:
        current_package, current_type = pending.pop(0)
        spec = parse_message_string(current_package, current_type, _msg_file_text(current_package, current_type))
        for field in spec.fields:
            if field.type.is_primitive_type():
                continue
            dependency = (field.type.pkg_name or current_package, field.type.type)
            if dependency in seen:
                continue
            seen.add(dependency)
            pending.append(dependency)
            blocks.append(f"{DEFINITION_SEPARATOR}\nMSG: {dependency[0]}/{dependency[1]}\n{_msg_file_text(*dependency)}")
    return "\n".join(block.rstrip("\n") for block in blocks) + "\n"


@dataclass(frozen=True)
class WriterOptions:
    """How a recording is chunked and compressed."""

    chunk_size: int = 1024 * 1024
    compression: str = "zstd"

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"unknown compression {self.compression!r}; choose one of {sorted(COMPRESSIONS)}")
        if self.chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {self.chunk_size}")


class RecordingWriter:
    """Writes CDR messages of ROS 2 topics to an MCAP file (profile ros2)."""

    def __init__(self, path: str | Path, options: WriterOptions = WriterOptions()):
        """Create ``path`` and start the recording; a file, folder or symlink (even a dangling one)
        already there is a FileExistsError: the file is created exclusively (O_EXCL), so nothing
        planted between a check and the open is ever followed or overwritten."""
        self.path = Path(path)
        self._stream: IO[bytes] = open(self.path, "xb")
        self._writer = Writer(
            self._stream,
            chunk_size=options.chunk_size,
            compression=COMPRESSIONS[options.compression],
        )
        self._writer.start(profile=Profile.ROS2, library="icl-ros recorder")
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self.message_count = 0
        self._closed = False

    def add_topic(self, topic: str, type_name: str, durability: str = "volatile") -> None:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``); a topic is registered once."""
        if topic in self._channel_ids:
            return
        if type_name not in self._schema_ids:
            self._schema_ids[type_name] = self._writer.register_schema(
                type_name, SchemaEncoding.ROS2, message_definition(type_name).encode()
            )
        self._channel_ids[topic] = self._writer.register_channel(
            topic, MessageEncoding.CDR, self._schema_ids[type_name], {DURABILITY_KEY: durability}
        )

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics registered so far."""
        return tuple(self._channel_ids)

    def write(self, topic: str, cdr: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message of a registered topic; a chunk that fills up reaches the OS at once.

        ``publish_time_ns`` is the sender's clock: one that MCAP cannot hold (not in [0, 2**64),
        e.g. a clock before 1970) or None is replaced by ``log_time_ns``."""
        if topic not in self._channel_ids:
            raise KeyError(f"topic {topic!r} is not registered; registered: {list(self._channel_ids)}")
        if publish_time_ns is None or not 0 <= publish_time_ns < 2**64:
            publish_time_ns = log_time_ns
        self._writer.add_message(
            channel_id=self._channel_ids[topic],
            log_time=log_time_ns,
            data=cdr,
            publish_time=publish_time_ns,
            sequence=self.message_count,
        )
        self.message_count += 1
        self._stream.flush()

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and hand everything to the OS."""
        if not self._closed:
            self._writer.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self._closed:
            return
        self._writer.finish()
        self._stream.close()
        self._closed = True


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording with its channel's topic and schema."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    cdr: bytes
    durability: str


def iter_records(path: str | Path) -> Iterator[RecordedMessage]:
    """Every message of ``path`` in file order; a file cut off by a crash yields its whole chunks.

    The records are read front to back (no summary needed), so a recording whose writer was
    killed is read up to its last complete record; a damaged tail ends the iteration. A file
    that does not even start like an MCAP file, or a message on a channel that was never
    defined, raises ValueError naming the file.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as stream:
        reader = StreamReader(stream, skip_magic=False, emit_chunks=False, validate_crcs=True)
        records = iter(reader.records)
        started = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, struct.error) as error:
                if not started:
                    raise ValueError(f"{path} is not an MCAP recording ({str(error) or 'it ends before its first record'})") from error
                return  # a truncated tail: everything before it has been yielded
            started = True
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None or channel.schema_id not in schemas:
                    raise ValueError(f"{path} is damaged: a message on channel {record.channel_id}, "
                                     f"which the file does not define before it")
                yield RecordedMessage(
                    topic=channel.topic,
                    type_name=schemas[channel.schema_id].name,
                    log_time_ns=record.log_time,
                    publish_time_ns=record.publish_time,
                    cdr=record.data,
                    durability=channel.metadata.get(DURABILITY_KEY, "volatile"),
                )

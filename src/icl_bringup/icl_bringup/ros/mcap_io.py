"""MCAP files in the ROS 2 profile, the way ``ros2 bag record -s mcap`` (rosbag2, ROS 2 Jazzy)
writes them, and rosbag2 bag folders (no rclpy here).

A recording has profile ``ros2``; each topic is a channel with message encoding ``cdr``, the
metadata ``offered_qos_profiles`` (its publishers' QoS, rosbag2's YAML) and ``topic_type_hash``
(``RIHS01_...``), and a schema of encoding ``ros2msg`` named like ``sensor_msgs/msg/Image``, whose
text is the type's ``.msg`` definition followed by the definitions of every type it uses, each
after a ``====...====`` line and ``MSG: pkg/Type``. Payloads are the CDR bytes exactly as they
travelled on the wire, so Foxglove, ``ros2 bag``, ``rosbags`` and ``mcap_ros2`` can decode them.
A finished file ends with a ``rosbag2`` metadata record (``serialized_metadata``: the bag's
metadata YAML, ``ROS_DISTRO``). A bag folder (:meth:`RecordingWriter.create_bag`) holds
``<name>_0.mcap`` and the same metadata as ``metadata.yaml``, what ``ros2 bag info``/``play`` and
``rosbags.rosbag2.Reader`` open.

Recordings from strangers are read within bounds (:func:`iter_records`): no read asks for more
bytes than the file has left, a chunk is decompressed only up to its stated size and only if that
is at most :data:`MAX_CHUNK_BYTES`, and a message over :data:`MAX_MESSAGE_BYTES` is skipped; what
is skipped is counted in a :class:`ReadReport`.

Crash safety: messages go into chunks (compressed, ``chunk_size`` bytes at most); a chunk is
written and the file flushed to the operating system as soon as it is closed, and
:meth:`RecordingWriter.flush` closes the open chunk early (the recorder does that on a timer).
After a SIGKILL the file lacks only its summary, footer and metadata record (and a bag folder its
``metadata.yaml``): every closed chunk is intact and :func:`iter_records` reads them, stopping
cleanly at the truncated tail.
"""
from __future__ import annotations

import dataclasses
import errno
import importlib
import json
import os
import re
import reprlib
import struct
import sys
import zlib
from collections import Counter
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path, PurePath
from typing import IO, Iterator, Sequence

import lz4.frame
import yaml
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosidl_adapter.parser import parse_message_string

from icl_common.core.atomic_files import write_text_atomically
from icl_common.core.log_text import clip

#: The line that separates the definitions of dependent types in a ``ros2msg`` schema.
DEFINITION_SEPARATOR = "=" * 80
#: Compression names accepted on the command line.
COMPRESSIONS: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
#: rosbag2's channel metadata keys (its MCAP storage plugin) and its metadata record's name.
QOS_KEY = "offered_qos_profiles"
TYPE_HASH_KEY = "topic_type_hash"
BAG_METADATA_RECORD = "rosbag2"
#: The metadata file of a bag folder and the ``rosbag2_bagfile_information`` version of ROS 2 Jazzy.
METADATA_FILE = "metadata.yaml"
BAG_METADATA_VERSION = 9
#: A metadata.yaml larger than this is refused unread (rosbag2's are a few kB per topic).
MAX_METADATA_BYTES = 16 * 1024 * 1024
#: Topics of the ROS infrastructure, which every node publishes itself: ``icl record --all`` leaves
#: them out and ``icl replay`` does not republish them.
INFRASTRUCTURE_TOPICS = frozenset({"/rosout", "/parameter_events"})
#: The largest message a recording holds that is recorded and replayed (a 1024 x 1024 rgb8 frame is
#: 3 MiB); a larger one is skipped and counted.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
#: The largest chunk (uncompressed) that is read: the recorder's chunks hold at most
#: ``--chunk-size`` (at most :data:`MAX_CHUNK_SIZE`) of messages plus one message. A larger chunk is
#: skipped unread and counted.
MAX_CHUNK_BYTES = 64 * 1024 * 1024
#: The largest ``--chunk-size`` of a recording.
MAX_CHUNK_SIZE = 32 * 1024 * 1024
#: A channel's ``offered_qos_profiles`` longer than this is refused unparsed (rosbag2's take about
#: 300 characters per publisher).
MAX_QOS_TEXT = 64 * 1024
#: The longest message type name that is looked up (``pkg/msg/Type``; a file name holds 255 bytes).
MAX_TYPE_NAME_LENGTH = 255
#: Channel metadata key of recordings made before the rosbag2 metadata: the durability recorded.
LEGACY_DURABILITY_KEY = "icl_durability"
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
    if len(type_name) > MAX_TYPE_NAME_LENGTH:
        raise ValueError(f"not a ROS 2 message type name: {clip(type_name, 60)} (longer than "
                         f"{MAX_TYPE_NAME_LENGTH} characters)")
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
        try:
            registered = (share / "ament_index" / "resource_index" / "packages" / package).is_file()
            if registered and (share / package / "msg").is_dir():
                return share / package
        except OSError:  # e.g. a name the file system cannot hold: no such package
            continue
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


def _dependencies(package: str, type_short: str) -> list[tuple[str, str]]:
    """The message types that the fields of ``package/type_short`` use, in name order (as rosbag2's
    ``std::set``), parsed by rosidl's own .msg parser."""
    spec = parse_message_string(package, type_short, _msg_file_text(package, type_short))
    used = {(field.type.pkg_name or package, field.type.type) for field in spec.fields if not field.type.is_primitive_type()}
    return sorted(used, key=lambda dependency: f"{dependency[0]}/{dependency[1]}")


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name`` as ``ros2 bag record`` writes it (rosbag2's
    ``LocalMessageDefinitionSource``): the installed .msg text, then depth-first every dependency
    not written yet, each after a newline, the separator line and ``MSG: pkg/Type``."""
    written: set[tuple[str, str]] = set()

    def with_dependencies(package: str, type_short: str) -> str:
        text = _msg_file_text(package, type_short)
        for dependency in _dependencies(package, type_short):
            if dependency not in written:
                written.add(dependency)
                text += f"\n{DEFINITION_SEPARATOR}\nMSG: {dependency[0]}/{dependency[1]}\n" + with_dependencies(*dependency)
        return text

    return with_dependencies(*split_type_name(type_name))


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash of ``type_name`` (``pkg/msg/Type``) from the type description that
    rosidl generated when the package was built (``share/<pkg>/msg/<Type>.json``); "" if there is none."""
    package, type_short = split_type_name(type_name)
    full_name = f"{package}/msg/{type_short}"
    for share in _interface_share_dirs():
        path = share / package / "msg" / f"{type_short}.json"
        try:
            hashes = json.loads(path.read_text())["type_hashes"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        for entry in hashes if isinstance(hashes, list) else ():
            if isinstance(entry, dict) and entry.get("type_name") == full_name and str(entry.get("hash_string", "")).startswith("RIHS01_"):
                return entry["hash_string"]
    return ""


class _PlainDumper(yaml.SafeDumper):
    """YAML without anchors and aliases (``&id001``): every value written where it is used."""

    def ignore_aliases(self, data: object) -> bool:
        return True


def _yaml_text(data: object) -> str:
    """``data`` as block YAML in its own key order, the layout rosbag2's yaml-cpp writes."""
    return yaml.dump(data, Dumper=_PlainDumper, sort_keys=False)


def offered_qos_yaml(profiles: Sequence[Qos]) -> str:
    """``profiles`` as rosbag2 Jazzy serializes ``offered_qos_profiles`` (metadata version 9): a YAML
    list, policies by name (``reliable``, ``transient_local``), durations as ``sec``/``nsec``."""
    return _yaml_text(dump_qos_v9(list(profiles))) if profiles else ""


def parse_offered_qos(text: str) -> tuple[Qos, ...]:
    """The QoS profiles of an ``offered_qos_profiles`` YAML string, in either rosbag2 form (policy
    names, version 9, or numbers, before); ValueError naming what is wrong."""
    if len(text) > MAX_QOS_TEXT:
        raise ValueError(f"offered_qos_profiles is longer than {MAX_QOS_TEXT} characters ({len(text)})")
    try:
        profiles = tuple(parse_qos(text))
    except (ReaderError, KeyError, TypeError, ValueError, AttributeError, RecursionError) as error:
        raise ValueError(f"offered_qos_profiles is not a list of rosbag2 QoS profiles ({clip(str(error))})") from error
    for profile in profiles:
        bad = _bad_qos_fields(profile)
        if bad:
            raise ValueError(f"offered_qos_profiles holds a profile with a bad depth, duration or flag: {clip(', '.join(bad))}")
    return profiles


#: reprlib for values from a file: a few levels and items of each, whatever the structure holds
#: (a YAML alias bomb is a small text whose structure has billions of items).
_SHORT_REPR = reprlib.Repr()
_SHORT_REPR.maxlevel, _SHORT_REPR.maxtuple, _SHORT_REPR.maxlist, _SHORT_REPR.maxdict = 3, 4, 4, 4
_SHORT_REPR.maxstring = _SHORT_REPR.maxother = 60


def _bad_qos_fields(profile: Qos) -> list[str]:
    """``name=value`` of each field of ``profile`` that is not what rosbag2 writes (a count or
    duration part that is not an int >= 0, a flag that is not a bool), each value cut short by
    :data:`_SHORT_REPR` (never the whole structure's ``repr``, which a YAML alias bomb makes endless)."""
    numbers = {"depth": profile.depth}
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        span = getattr(profile, name)
        numbers.update({f"{name}.sec": span.sec, f"{name}.nsec": span.nsec})
    bad = [f"{name}={_SHORT_REPR.repr(value)}" for name, value in numbers.items()
           if not (type(value) is int and value >= 0)]
    if type(profile.avoid_ros_namespace_conventions) is not bool:
        bad.append(f"avoid_ros_namespace_conventions={_SHORT_REPR.repr(profile.avoid_ros_namespace_conventions)}")
    return bad


def _legacy_profiles(durability: str) -> tuple[Qos, ...]:
    """What a recording made before rosbag2 metadata (channel key ``icl_durability``) said: a
    reliable publisher, transient-local or volatile."""
    forever = QosTime(*divmod(2**63 - 1, 10**9))
    kind = QosDurability.TRANSIENT_LOCAL if durability == "transient_local" else QosDurability.VOLATILE
    return (Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, kind, forever, forever, QosLiveliness.AUTOMATIC,
                forever, False),)


def ros_distro() -> str:
    """The ROS distribution a recording names: ``$ROS_DISTRO`` (as rosbag2), else jazzy (rclpy 7.1)."""
    return os.environ.get("ROS_DISTRO") or "jazzy"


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


@dataclass(frozen=True)
class TopicRecord:
    """What a recording keeps about one topic besides its messages."""

    type_name: str
    offered_qos: tuple[Qos, ...]
    type_hash: str


class RecordingWriter:
    """Writes CDR messages of ROS 2 topics to an MCAP file (profile ros2) with rosbag2's metadata:
    each channel's ``offered_qos_profiles`` and ``topic_type_hash``, and at the end a ``rosbag2``
    metadata record; :meth:`create_bag` makes a bag folder with ``metadata.yaml`` too.

    A write that fails (a full disk: ``OSError(ENOSPC)``) is raised once, as :class:`RecordingFailed`
    with one line; the file is cut back to the end of its last whole record, later writes are
    refused, and :meth:`close` ends the file there (metadata record and footer, without a summary)
    and writes the metadata of the messages the file holds."""

    def __init__(self, path: str | Path, options: WriterOptions = WriterOptions()):
        """Create ``path`` and start the recording; a file, folder or symlink (even a dangling one)
        already there is a FileExistsError: the file is created exclusively (O_EXCL), so nothing
        planted between a check and the open is ever followed or overwritten."""
        self.path = Path(path)
        self.bag_folder: Path | None = None
        self._stream: IO[bytes] = open(self.path, "xb")
        self._fd = os.dup(self._stream.fileno())  # to cut the file back even if the stream is broken
        self._good = 0  # the file's length after its last whole record
        self.failed: OSError | None = None
        self._writer = Writer(
            self._stream,
            chunk_size=options.chunk_size,
            compression=COMPRESSIONS[options.compression],
        )
        self._guarded(lambda: self._writer.start(profile=Profile.ROS2, library="icl-ros recorder"))
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._topics: dict[str, TopicRecord] = {}
        self._counts: dict[str, int] = {}
        self._first_ns: int | None = None
        self._last_ns = 0
        self.message_count = 0
        self._closed = False

    @classmethod
    def create_bag(cls, folder: str | Path, options: WriterOptions = WriterOptions()) -> "RecordingWriter":
        """Start a rosbag2 bag folder as ``ros2 bag record -s mcap -o folder`` makes it: ``folder/``
        holding ``<name>_0.mcap``; :meth:`close` writes ``metadata.yaml`` beside it. The folder is
        created with ``mkdir``, so anything already there (a folder, file or symlink) is a
        FileExistsError and nothing is written into it."""
        folder = Path(folder)
        os.mkdir(folder)
        writer = cls(folder / f"{folder.name}_0.mcap", options)
        writer.bag_folder = folder
        return writer

    def add_topic(self, topic: str, type_name: str, offered_qos: Sequence[Qos] = (), topic_type_hash: str | None = None) -> None:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``), with the QoS profiles its
        publishers offered and its type hash (None: the installed type's, :func:`type_hash`); a
        topic is registered once."""
        if topic in self._channel_ids:
            return
        self._check_not_failed()
        record = TopicRecord(type_name, tuple(offered_qos), type_hash(type_name) if topic_type_hash is None else topic_type_hash)
        if type_name not in self._schema_ids:
            definition = message_definition(type_name).encode()
            self._schema_ids[type_name] = self._guarded(
                lambda: self._writer.register_schema(type_name, SchemaEncoding.ROS2, definition))
        metadata = {QOS_KEY: offered_qos_yaml(record.offered_qos), TYPE_HASH_KEY: record.type_hash}
        self._channel_ids[topic] = self._guarded(
            lambda: self._writer.register_channel(topic, MessageEncoding.CDR, self._schema_ids[type_name], metadata))
        self._topics[topic] = record
        self._counts[topic] = 0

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
        self._check_not_failed()
        if publish_time_ns is None or not 0 <= publish_time_ns < 2**64:
            publish_time_ns = log_time_ns

        def add() -> None:
            self._writer.add_message(channel_id=self._channel_ids[topic], log_time=log_time_ns, data=cdr,
                                     publish_time=publish_time_ns, sequence=self.message_count)
            self._stream.flush()

        self._guarded(add)
        self.message_count += 1
        self._counts[topic] += 1
        self._first_ns = log_time_ns if self._first_ns is None else min(self._first_ns, log_time_ns)
        self._last_ns = max(self._last_ns, log_time_ns)

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and hand everything to the OS."""
        if not self._closed and self.failed is None:
            self._guarded(self._writer.flush)

    def _check_not_failed(self) -> None:
        if self.failed is not None:
            raise RecordingFailed(f"the recording stopped after a failed write ({_os_reason(self.failed)})")

    def _guarded(self, operation):
        """``operation()``, after which the file's whole records are on disk; an OSError there cuts the
        file back to its last whole record and is raised as one :class:`RecordingFailed`."""
        try:
            result = operation()
            self._stream.flush()
        except OSError as error:
            self.failed = error
            self._cut_back()
            raise RecordingFailed(f"cannot write {self.path}: {_os_reason(error)}") from None
        self._good = self._stream.tell()
        return result

    def _cut_back(self) -> None:
        """Cut the file back to the end of its last whole record (what a failed write left after it goes)."""
        try:
            os.ftruncate(self._fd, self._good)
        except OSError:
            pass

    def bag_metadata(self) -> dict:
        """The recording's ``rosbag2_bagfile_information`` (metadata version 9, as rosbag2 Jazzy
        writes it): storage, times and counts of the messages so far, every topic's metadata."""
        start = self._first_ns or 0
        duration = {"nanoseconds": self._last_ns - start if self.message_count else 0}
        return {
            "version": BAG_METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": duration,
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": topic, "type": record.type_name, "serialization_format": "cdr",
                                    "offered_qos_profiles": dump_qos_v9(list(record.offered_qos)),
                                    "type_description_hash": record.type_hash},
                 "message_count": self._counts[topic]}
                for topic, record in self._topics.items()
            ],
            "compression_format": "",  # rosbag2's own compression; MCAP compresses its chunks
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": duration, "message_count": self.message_count}],
            "custom_data": None,
            "ros_distro": ros_distro(),
        }

    def close(self) -> None:
        """Write the ``rosbag2`` metadata record, the summary and footer, close the file and, for a
        bag folder, write its ``metadata.yaml`` (atomically: a temporary file renamed) (idempotent).

        After a failed write (or one here), the file ends at its last whole record with the
        metadata record and a footer without summary (or, where even that does not fit, as a killed
        recorder leaves it: :func:`iter_records` reads it either way), and the metadata counts the
        messages the file holds. Raises one :class:`RecordingFailed` naming what could not be written."""
        if self._closed:
            return
        self._closed = True
        if self.failed is None:
            try:
                metadata = self.bag_metadata()
                self._guarded(lambda: self._writer.add_metadata(BAG_METADATA_RECORD, {
                    "serialized_metadata": _yaml_text(metadata), "ROS_DISTRO": metadata["ros_distro"]}))
                self._guarded(self._writer.finish)
            except RecordingFailed:
                pass
        problems = []
        if self.failed is not None:
            problems.append(f"cannot write {self.path.name}: {_os_reason(self.failed)}")
            self._end_after_failure()
        try:
            self._stream.close()
        except OSError:
            pass  # a buffer a failed write left; the file was cut back to its whole records
        os.close(self._fd)
        if self.bag_folder is not None:
            try:
                write_text_atomically(self.bag_folder / METADATA_FILE,
                                      _yaml_text({"rosbag2_bagfile_information": self.bag_metadata()}))
            except OSError as error:
                problems.append(f"cannot write {METADATA_FILE}: {_os_reason(error)}")
        if problems:
            kept = f"{self.message_count} messages kept in {self.path}"
            raise RecordingFailed(f"{'; '.join(problems)}; {kept}")

    def _end_after_failure(self) -> None:
        """Count what the file holds (read back), then end it at its last whole record: the metadata
        record, a data end and a footer without summary; cut back again if even that fails."""
        self._cut_back()
        self._recount()
        metadata = self.bag_metadata()
        tail = RecordBuilder()
        Metadata(name=BAG_METADATA_RECORD, metadata={"serialized_metadata": _yaml_text(metadata),
                                                     "ROS_DISTRO": metadata["ros_distro"]}).write(tail)
        DataEnd(data_section_crc=0).write(tail)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(tail)
        data = tail.end() + MCAP0_MAGIC
        try:
            if os.pwrite(self._fd, data, self._good) != len(data):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError:
            self._cut_back()

    def _recount(self) -> None:
        """Set the counts and times to those of the messages the file holds (after a failed write,
        the open chunk's messages are not among them)."""
        counts = dict.fromkeys(self._counts, 0)
        first, last = None, 0
        try:
            for message in iter_records(self.path):
                counts[message.topic] = counts.get(message.topic, 0) + 1
                first = message.log_time_ns if first is None else min(first, message.log_time_ns)
                last = max(last, message.log_time_ns)
        except (OSError, ValueError):  # not even the file's start was written
            pass
        self._counts, self._first_ns, self._last_ns = counts, first, last
        self.message_count = sum(counts.values())


class RecordingFailed(OSError):
    """A recording's file could not be written (one line: the file and the reason)."""


def _os_reason(error: OSError) -> str:
    """An OSError in words, without its traceback: ``No space left on device``."""
    return error.strerror or str(error) or type(error).__name__


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording with its channel's topic, schema and recorded QoS profiles."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    cdr: bytes
    offered_qos: tuple[Qos, ...]


def _channel_qos(channel: Channel, path: str | Path) -> tuple[Qos, ...]:
    """The QoS profiles a channel records: rosbag2's ``offered_qos_profiles``, else what a recording
    of this recorder before it kept (``icl_durability``), else none."""
    if QOS_KEY in channel.metadata:
        try:
            return parse_offered_qos(channel.metadata[QOS_KEY])
        except ValueError as error:
            raise ValueError(f"{path}: channel {clip(channel.topic)}: {error}") from error
    if LEGACY_DURABILITY_KEY in channel.metadata:
        return _legacy_profiles(channel.metadata[LEGACY_DURABILITY_KEY])
    return ()


@dataclass
class ReadReport:
    """What :func:`iter_records` left out of a recording: ``skipped`` counts each reason (messages
    or chunks), ``stopped`` says why reading ended before the file's end (None: it did not)."""

    skipped: Counter = field(default_factory=Counter)
    stopped: str | None = None

    def notes(self) -> list[str]:
        """One line per reason, for stderr."""
        lines = [f"skipped {count} {reason}" for reason, count in self.skipped.items()]
        return lines + ([self.stopped] if self.stopped else [])


class _RecordBeyondEnd(EndOfFile):
    """A record (or a field of one) claims more bytes than the file has left."""


class _BoundedReads:
    """The file as mcap's :class:`StreamReader` reads it, never asked for more than it has left: a
    length field claiming more (a cut-off tail, or a crafted 2**63) ends the reading before
    anything is allocated."""

    def __init__(self, stream: IO[bytes], size: int) -> None:
        self._stream, self.size, self.position = stream, size, 0

    def read(self, length: int = -1) -> bytes:
        left = self.size - self.position
        if length < 0 or length > left:
            if left == 0:
                raise EndOfFile()
            raise _RecordBeyondEnd(f"a record at byte {self.position} claims {length} bytes, the file has {left} left")
        data = self._stream.read(length)
        self.position += len(data)
        return data


class _SkippedChunk(Exception):
    """A chunk that is not read; the message is the reason, counted in the :class:`ReadReport`."""


def _chunk_data(chunk: Chunk) -> bytes:
    """The records of ``chunk``, decompressed to at most its stated size (which must be at most
    :data:`MAX_CHUNK_BYTES`, and must match the data and its CRC); _SkippedChunk says why not."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise _SkippedChunk(f"chunks larger than {MAX_CHUNK_BYTES} bytes uncompressed (the size bound)")
    try:
        if chunk.compression == "":
            data = chunk.data
        elif chunk.compression == "zstd":  # a stream read: the frame's own content size is not trusted
            data = zstandard.ZstdDecompressor().stream_reader(chunk.data, read_across_frames=True).read(size + 1)
        elif chunk.compression == "lz4":
            data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
        else:
            raise _SkippedChunk("chunks of an unknown compression")
    except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError) as error:  # lz4 raises RuntimeError
        raise _SkippedChunk("chunks whose data does not decompress") from error
    if len(data) != size:
        raise _SkippedChunk("chunks whose data is not their stated size")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _SkippedChunk("chunks whose CRC does not match their data")
    return data


def _chunk_records(chunk: Chunk) -> list:
    """The records of ``chunk`` (mcap's own parser, on the bounded decompression of :func:`_chunk_data`)."""
    data = _chunk_data(chunk)
    try:
        return breakup_chunk(dataclasses.replace(chunk, compression="", data=data))
    except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError) as error:
        raise _SkippedChunk("chunks whose records are damaged") from error


def iter_records(path: str | Path, report: ReadReport | None = None) -> Iterator[RecordedMessage]:
    """Every message of ``path`` in file order; a file cut off by a crash yields its whole chunks.

    The records are read front to back (no summary needed), so a recording whose writer was
    killed is read up to its last complete record; a damaged tail ends the iteration (``report``
    says where). Within bounds: a chunk over :data:`MAX_CHUNK_BYTES`, or whose data does not
    decompress to its size and CRC, and a message over :data:`MAX_MESSAGE_BYTES` are skipped and
    counted in ``report``. A file that does not even start like an MCAP file, a message on a
    channel that was never defined or a channel whose ``offered_qos_profiles`` is no QoS list
    raises ValueError naming the file.
    """
    report = ReadReport() if report is None else report
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[Channel, tuple[Qos, ...]]] = {}
    with open(path, "rb") as stream:
        bounded = _BoundedReads(stream, os.fstat(stream.fileno()).st_size)
        reader = StreamReader(bounded, skip_magic=False, emit_chunks=True, validate_crcs=True,
                              record_size_limit=MAX_CHUNK_BYTES + 1024)
        records = iter(reader.records)
        pending: list = []
        started = False
        while True:
            if pending:
                record = pending.pop()
            else:
                try:
                    record = next(records)
                except StopIteration:
                    return
                except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError) as error:
                    if not started:
                        raise ValueError(f"{path} is not an MCAP recording ({clip(str(error)) or 'it ends before its first record'})") from error
                    if bounded.position < bounded.size or isinstance(error, _RecordBeyondEnd):
                        report.stopped = (f"{path} ends in a cut-off or damaged record "
                                          f"({clip(str(error) or type(error).__name__)}); read the records before it")
                    return  # a truncated tail: everything before it has been yielded
            started = True
            if isinstance(record, Chunk):
                try:
                    pending = _chunk_records(record)[::-1]
                except _SkippedChunk as reason:
                    report.skipped[str(reason)] += 1
                continue
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = (record, _channel_qos(record, path))
            elif isinstance(record, Message):
                channel, offered_qos = channels.get(record.channel_id, (None, ()))
                if channel is None or channel.schema_id not in schemas:
                    raise ValueError(f"{path} is damaged: a message on channel {record.channel_id}, "
                                     f"which the file does not define before it")
                if len(record.data) > MAX_MESSAGE_BYTES:
                    report.skipped[f"messages larger than {MAX_MESSAGE_BYTES} bytes (the size bound)"] += 1
                    continue
                yield RecordedMessage(
                    topic=channel.topic,
                    type_name=schemas[channel.schema_id].name,
                    log_time_ns=record.log_time,
                    publish_time_ns=record.publish_time,
                    cdr=record.data,
                    offered_qos=offered_qos,
                )


def bag_files(folder: Path) -> tuple[list[Path], str | None]:
    """The MCAP files of the bag folder ``folder``: those its ``metadata.yaml`` lists
    (``relative_file_paths``, file names only, so none lies outside the folder). Without a readable
    metadata.yaml (a recorder that was killed writes none) every ``*.mcap`` in the folder, in name
    order, and a note saying why. ValueError when there is no file to read."""
    try:
        names = _listed_files(folder / METADATA_FILE)
        files = [folder / PurePath(name).name for name in names]
        missing = [file.name for file in files if not file.is_file()]
        if missing:
            raise ValueError(f"it lists {clip(', '.join(missing))}, which the folder lacks")
        return files, None
    except FileNotFoundError:
        note = f"{folder} has no {METADATA_FILE} (was the recorder killed?); reading the folder's .mcap files"
    except ValueError as error:
        note = f"{folder / METADATA_FILE} is unusable ({error}); reading the folder's .mcap files"
    files = sorted(path for path in folder.glob("*.mcap") if path.is_file())
    if not files:
        raise ValueError(f"{folder} is not a recording: {note.split('; ')[0]}, and it holds no .mcap file")
    return files, note


def _listed_files(metadata_file: Path) -> list[str]:
    """``relative_file_paths`` of a rosbag2 ``metadata.yaml``; FileNotFoundError when there is none,
    ValueError naming what is wrong with it."""
    try:
        with open(metadata_file, "rb") as stream:
            text = stream.read(MAX_METADATA_BYTES + 1)
    except FileNotFoundError:
        raise
    except OSError as error:
        raise ValueError(error.strerror or str(error)) from error
    if len(text) > MAX_METADATA_BYTES:
        raise ValueError(f"larger than {MAX_METADATA_BYTES} bytes")
    try:
        names = yaml.safe_load(text)["rosbag2_bagfile_information"]["relative_file_paths"]
    except (yaml.YAMLError, KeyError, TypeError, IndexError, RecursionError) as error:
        raise ValueError(f"not rosbag2 metadata: {clip(str(error) or type(error).__name__)}") from error
    if not isinstance(names, list) or not names or not all(isinstance(name, str) and PurePath(name).name for name in names):
        raise ValueError("its relative_file_paths is not a list of file names")
    return names

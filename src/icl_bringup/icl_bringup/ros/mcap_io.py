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

Crash safety: messages go into chunks (compressed, ``chunk_size`` bytes at most); a chunk is
written and the file flushed to the operating system as soon as it is closed, and
:meth:`RecordingWriter.flush` closes the open chunk early (the recorder does that on a timer).
After a SIGKILL the file lacks only its summary, footer and metadata record (and a bag folder its
``metadata.yaml``): every closed chunk is intact and :func:`iter_records` reads them, stopping
cleanly at the truncated tail.
"""
from __future__ import annotations

import importlib
import json
import os
import re
import struct
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path, PurePath
from typing import IO, Iterator, Sequence

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer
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
    try:
        profiles = tuple(parse_qos(text))
    except (ReaderError, KeyError, TypeError, ValueError, AttributeError, RecursionError) as error:
        raise ValueError(f"offered_qos_profiles is not a list of rosbag2 QoS profiles ({clip(str(error))})") from error
    for profile in profiles:
        times = (profile.deadline, profile.lifespan, profile.liveliness_lease_duration)
        numbers = [profile.depth, *(part for span in times for part in span)]
        if not all(type(number) is int and number >= 0 for number in numbers) or type(profile.avoid_ros_namespace_conventions) is not bool:
            raise ValueError(f"offered_qos_profiles holds a profile with a bad depth, duration or flag: {clip(repr(profile))}")
    return profiles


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
    metadata record; :meth:`create_bag` makes a bag folder with ``metadata.yaml`` too."""

    def __init__(self, path: str | Path, options: WriterOptions = WriterOptions()):
        """Create ``path`` and start the recording; a file, folder or symlink (even a dangling one)
        already there is a FileExistsError: the file is created exclusively (O_EXCL), so nothing
        planted between a check and the open is ever followed or overwritten."""
        self.path = Path(path)
        self.bag_folder: Path | None = None
        self._stream: IO[bytes] = open(self.path, "xb")
        self._writer = Writer(
            self._stream,
            chunk_size=options.chunk_size,
            compression=COMPRESSIONS[options.compression],
        )
        self._writer.start(profile=Profile.ROS2, library="icl-ros recorder")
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
        record = TopicRecord(type_name, tuple(offered_qos), type_hash(type_name) if topic_type_hash is None else topic_type_hash)
        if type_name not in self._schema_ids:
            self._schema_ids[type_name] = self._writer.register_schema(
                type_name, SchemaEncoding.ROS2, message_definition(type_name).encode()
            )
        self._channel_ids[topic] = self._writer.register_channel(
            topic, MessageEncoding.CDR, self._schema_ids[type_name],
            {QOS_KEY: offered_qos_yaml(record.offered_qos), TYPE_HASH_KEY: record.type_hash},
        )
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
        self._counts[topic] += 1
        self._first_ns = log_time_ns if self._first_ns is None else min(self._first_ns, log_time_ns)
        self._last_ns = max(self._last_ns, log_time_ns)
        self._stream.flush()

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and hand everything to the OS."""
        if not self._closed:
            self._writer.flush()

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
        bag folder, write its ``metadata.yaml`` (atomically: a temporary file renamed) (idempotent)."""
        if self._closed:
            return
        metadata = self.bag_metadata()
        self._writer.add_metadata(BAG_METADATA_RECORD, {
            "serialized_metadata": _yaml_text(metadata),
            "ROS_DISTRO": metadata["ros_distro"],
        })
        self._writer.finish()
        self._stream.close()
        self._closed = True
        if self.bag_folder is not None:
            write_text_atomically(self.bag_folder / METADATA_FILE,
                              _yaml_text({"rosbag2_bagfile_information": metadata}))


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


def iter_records(path: str | Path) -> Iterator[RecordedMessage]:
    """Every message of ``path`` in file order; a file cut off by a crash yields its whole chunks.

    The records are read front to back (no summary needed), so a recording whose writer was
    killed is read up to its last complete record; a damaged tail ends the iteration. A file
    that does not even start like an MCAP file, a message on a channel that was never defined
    or a channel whose ``offered_qos_profiles`` is no QoS list raises ValueError naming the file.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[Channel, tuple[Qos, ...]]] = {}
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
                channels[record.id] = (record, _channel_qos(record, path))
            elif isinstance(record, Message):
                channel, offered_qos = channels.get(record.channel_id, (None, ()))
                if channel is None or channel.schema_id not in schemas:
                    raise ValueError(f"{path} is damaged: a message on channel {record.channel_id}, "
                                     f"which the file does not define before it")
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

"""``icl record`` / ``ros2 run icl_bringup record``: record ROS 2 topics to an MCAP file or a
rosbag2 bag folder (``--bag DIR``: ``DIR/DIR_0.mcap`` and ``metadata.yaml``, as ``ros2 bag record
-s mcap -o DIR`` makes it).

Topics are found by name (relative names resolve in the recorder's namespace): the recorder polls
the graph (``get_topic_names_and_types``) and subscribes, with raw CDR delivery, to each wanted
topic once it has a publisher, also when it appears later. As ``ros2 bag record``, the
subscription adapts to what the publishers offer (reliable only if they all are, so a best-effort
camera is recorded too; transient-local only if they all are, so a latched plan is), and the
channel keeps every publisher's offered QoS and the type hash. See
:mod:`icl_bringup.ros.mcap_io` for the file layout and crash safety.

A write that fails (a full disk) stops the recording with one line on stderr and exit status 1:
the file keeps its whole records and ends there, and its metadata counts what it holds. Once the
recorder is stopping, further SIGINT/SIGTERM are noted and the recording is finished all the same.
"""
from __future__ import annotations

import argparse
import functools
import signal
import sys
import time
from enum import Enum
from pathlib import Path
from typing import Sequence

from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.validate_topic_name import validate_topic_name
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from icl_bringup.ros.mcap_io import (COMPRESSIONS, INFRASTRUCTURE_TOPICS, MAX_CHUNK_SIZE, MAX_MESSAGE_BYTES,
                                     RecordingFailed, RecordingWriter, WriterOptions, message_class, type_hash)
from icl_common.core.log_text import clip
from icl_common.ros.nodes import matching_qos, run_node, without_ros_args
from icl_common.core.topics import CAMERA_INFO_TOPIC, DESIGN_TOPICS

#: The topics recorded when no topic is named: the DESIGN.md graph's and the camera model beside the
#: image (what a recording needs to be used as a camera's).
DEFAULT_TOPICS: tuple[str, ...] = (*DESIGN_TOPICS, CAMERA_INFO_TOPIC)
#: The longest ``--flush-interval`` and ``--discovery-period`` (seconds).
MAX_PERIOD_S = 3600.0
#: Messages each recording subscription queues (rosbag2's default depth).
RECORD_QUEUE_DEPTH = 100


def _qos_time(duration: Duration) -> QosTime:
    return QosTime(*divmod(duration.nanoseconds, 10**9))


def _enum(kind: type[Enum], value: int) -> Enum:
    """``kind(value)``, or its UNKNOWN member for a value it does not have."""
    try:
        return kind(int(value))
    except ValueError:
        return kind.UNKNOWN


def offered_qos(profile: QoSProfile) -> Qos:
    """A publisher's offered QoS as rosbag2 records it (its policies' rmw numbers, durations in
    sec/nsec; DDS does not tell the history, so that is ``unknown``, depth 0, as in ros2 bag)."""
    return Qos(_enum(QosHistory, profile.history), profile.depth, _enum(QosReliability, profile.reliability),
               _enum(QosDurability, profile.durability), _qos_time(profile.deadline), _qos_time(profile.lifespan),
               _enum(QosLiveliness, profile.liveliness), _qos_time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


class RecorderNode(Node):
    """Subscribes to topics as they appear and writes every message to a :class:`RecordingWriter`."""

    def __init__(self, writer: RecordingWriter, topics: Sequence[str], record_all: bool, discovery_period: float,
                 flush_interval: float, context: Context | None = None):
        super().__init__("icl_recorder", context=context)
        self.writer = writer
        self.wanted = tuple(self.resolve_topic_name(topic) for topic in topics)
        self.record_all = record_all
        self._recorded: dict[str, object] = {}
        self.oversized = 0  # messages over MAX_MESSAGE_BYTES, not recorded
        self.failed: str | None = None
        self.exit_code = 0
        self.create_timer(discovery_period, self._discover)
        self.create_timer(flush_interval, lambda: self._guarded(self.writer.flush))
        self._discover()
        what = "all topics" if record_all else ", ".join(self.wanted)
        self.get_logger().info(f"recording {clip(what)} to {writer.bag_folder or writer.path}")

    def finished(self) -> bool:
        """True once a write failed (the recording cannot go on)."""
        return self.failed is not None

    def _guarded(self, write) -> None:
        """``write()``; a failed write (:class:`RecordingFailed`, e.g. a full disk) stops the recording."""
        if self.failed is not None:
            return
        try:
            write()
        except RecordingFailed as error:
            self.failed, self.exit_code = str(error), 1
            self.get_logger().error(f"recording stopped: {error}")

    def _wanted(self, topic: str) -> bool:
        return topic not in INFRASTRUCTURE_TOPICS if self.record_all else topic in self.wanted

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or not self._wanted(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: wait to see what the publishers offer
            if len(types) > 1:
                self.get_logger().warning(f"topic {clip(topic)} has several types {clip(', '.join(types))}; "
                                          f"recording {clip(types[0])}")
            self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, type_name: str, publishers: Sequence[TopicEndpointInfo]) -> None:
        offers = [info.qos_profile for info in publishers]
        try:
            msg_type = message_class(type_name)
            qos = matching_qos(offers, RECORD_QUEUE_DEPTH)  # rosbag2's adapt_request_to_offers rule
            hash_string = self._type_hash(topic, type_name, publishers)
            self._guarded(lambda: self.writer.add_topic(topic, type_name, [offered_qos(offer) for offer in offers],
                                                        hash_string))
            if self.failed is not None:
                return
        except (ValueError, FileNotFoundError) as error:
            self.get_logger().error(f"cannot record {clip(topic)}: {clip(str(error))}")
            self._recorded[topic] = None  # do not retry every period
            return
        if len({(offer.reliability, offer.durability) for offer in offers}) > 1:
            self.get_logger().warning(f"the publishers of {clip(topic)} offer different QoS; subscribed "
                                      f"{qos.reliability.name.lower()}, {qos.durability.name.lower()} to match them all")
        self._recorded[topic] = self.create_subscription(
            msg_type, topic, functools.partial(self._on_message, topic), qos, raw=True
        )
        self.get_logger().info(f"subscribed to {clip(topic)} [{clip(type_name)}]")

    def _type_hash(self, topic: str, type_name: str, publishers: Sequence[TopicEndpointInfo]) -> str:
        """The type hash the publishers announce (as ros2 bag records it), or the installed type's
        when they announce none or several; a publisher whose type differs from the installed one
        (whose definition the recording holds) is warned about."""
        installed = type_hash(type_name)
        announced = {str(info.topic_type_hash) for info in publishers} - {""}
        if len(announced) != 1 or not next(iter(announced)).startswith("RIHS01_"):
            return installed
        (hash_string,) = announced
        if installed and hash_string != installed:
            self.get_logger().warning(f"the publishers of {clip(topic)} announce type hash {clip(hash_string)}, the "
                                      f"installed {clip(type_name)} is {installed}: the recorded definition may not "
                                      "match their data")
        return hash_string

    def _on_message(self, topic: str, cdr: bytes, info: dict) -> None:
        if len(cdr) > MAX_MESSAGE_BYTES:
            self.oversized += 1
            self.get_logger().warning(f"not recorded: a message of {len(cdr)} bytes on {clip(topic)}, over the "
                                      f"{MAX_MESSAGE_BYTES}-byte bound ({self.oversized} so far)",
                                      throttle_duration_sec=5.0)
            return
        self._guarded(lambda: self.writer.write(topic, cdr, time.time_ns(), info.get("source_timestamp")))


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """The recorder's command line; ROS arguments in ``argv`` are checked and left out."""
    parser = argparse.ArgumentParser(prog="icl record",
                                     description="Record ROS 2 topics to an MCAP file or a rosbag2 bag folder (profile ros2, CDR).")
    parser.add_argument("topics", nargs="*", help=f"topics to record (default: {' '.join(DEFAULT_TOPICS)})")
    output = parser.add_mutually_exclusive_group(required=True)
    output.add_argument("-o", "--output", type=Path, help="MCAP file to write (must not exist)")
    output.add_argument("--bag", type=Path, metavar="DIR",
                        help="bag folder to create (must not exist): DIR/DIR_0.mcap and metadata.yaml, as ros2 bag record -s mcap -o DIR")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic except /rosout and /parameter_events")
    parser.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd", help="chunk compression (default zstd)")
    parser.add_argument("--chunk-size", type=int, default=1024 * 1024,
                        help=f"bytes of messages per chunk (default 1 MiB, at most {MAX_CHUNK_SIZE // 1024**2} MiB)")
    parser.add_argument("--flush-interval", type=float, default=1.0, help="seconds after which an open chunk is closed and written (default 1)")
    parser.add_argument("--discovery-period", type=float, default=0.5, help="seconds between looks for new topics (default 0.5)")
    try:
        own_argv = without_ros_args(argv)
    except ValueError as error:
        parser.error(str(error))
    args = parser.parse_args(own_argv)
    target, what = (args.output, "output file") if args.output is not None else (args.bag, "bag folder")
    try:
        if target.exists() or target.is_symlink():
            parser.error(f"{what} {target} exists; choose a new name")
        if not target.parent.is_dir():
            parser.error(f"output folder {target.parent} does not exist; create it or choose another name")
    except OSError as error:  # e.g. a name too long for the file system
        parser.error(f"cannot use {what} {target}: {error.strerror}")
    if args.bag is not None and args.bag.name in ("", ".", ".."):
        parser.error(f"bag folder {args.bag} has no name of its own; name a new folder")
    for topic in args.topics:
        try:
            validate_topic_name(topic)
        except InvalidTopicNameException as error:
            parser.error(f"not a topic name: {clip(topic)} ({str(error).splitlines()[0]})")
    for option, high in (("chunk_size", MAX_CHUNK_SIZE), ("flush_interval", MAX_PERIOD_S), ("discovery_period", MAX_PERIOD_S)):
        value, flag = getattr(args, option), f"--{option.replace('_', '-')}"
        if not value > 0:
            parser.error(f"{flag} must be positive, got {value}")
        if not value <= high:
            parser.error(f"{flag} must be at most {f'{high:g} seconds' if isinstance(high, float) else f'{high} bytes'}, got {value}")
    return args


class _FinishOnSignals:
    """While recording and finishing, SIGINT/SIGTERM ask to stop (once the node spins, its own
    handler does) and, after the first, are answered with a note: a second Ctrl-C never cuts the
    finishing of the recording short."""

    def __init__(self) -> None:
        self.signals = 0

    def __call__(self, signum: int, frame: object) -> None:
        self.signals += 1
        if self.signals == 2:
            print("icl record: finishing the recording, a moment", file=sys.stderr)

    def __enter__(self) -> "_FinishOnSignals":
        self._previous = {sig: signal.signal(sig, self) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc_info: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM, then finish the recording (summary, footer, metadata)."""
    full_argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(full_argv)
    options = WriterOptions(chunk_size=args.chunk_size, compression=args.compression)
    target, what = (args.output, "output file") if args.output is not None else (args.bag, "bag folder")
    try:
        writer = RecordingWriter(args.output, options) if args.output is not None else RecordingWriter.create_bag(args.bag, options)
    except FileExistsError:  # created (or a symlink planted) since parse_args looked
        print(f"icl record: {what} {target} appeared after it was checked; nothing written to it, "
              "choose a new name", file=sys.stderr)
        return 2
    except (OSError, ValueError) as error:
        print(f"icl record: cannot create {target}: {getattr(error, 'strerror', None) or error}", file=sys.stderr)
        return 2
    topics = args.topics or DEFAULT_TOPICS
    nodes: list[RecorderNode] = []

    def make_node() -> RecorderNode:
        nodes.append(RecorderNode(writer, topics, args.all, args.discovery_period, args.flush_interval))
        return nodes[-1]

    close_error = None
    with _FinishOnSignals() as signals:
        try:
            status = run_node(make_node, "icl record", full_argv) if not signals.signals else 0
        finally:
            try:
                writer.close()
            except RecordingFailed as error:  # one line: what could not be written, what was kept
                close_error = str(error)
    failed = close_error or (nodes[-1].failed if nodes else None)
    if failed:
        print(f"icl record: {failed}", file=sys.stderr)
        return 1
    print(f"icl record: wrote {writer.message_count} messages on {len(writer.topics)} topics to {target}")
    return status


if __name__ == "__main__":
    sys.exit(main())

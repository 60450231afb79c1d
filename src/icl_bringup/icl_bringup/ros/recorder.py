"""``icl record`` / ``ros2 run icl_bringup record``: record ROS 2 topics to an MCAP file.

Topics are found by name: the recorder polls the graph (``get_topic_names_and_types``) and
subscribes, with raw CDR delivery, to each wanted topic once it has a publisher, also when it
appears later. The subscription matches what the publishers offer (transient-local if they all
are, best-effort if any is). See :mod:`icl_bringup.ros.mcap_io` for the file layout and crash safety.
"""
from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path
from typing import Sequence

from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from icl_bringup.ros.mcap_io import COMPRESSIONS, RecordingWriter, WriterOptions, message_class
from icl_common.core.log_text import clip
from icl_common.ros.nodes import run_node, without_ros_args
from icl_common.core.topics import DESIGN_TOPICS

#: The topics of the DESIGN.md graph (recorded when no topic is named).
DEFAULT_TOPICS: tuple[str, ...] = DESIGN_TOPICS
#: Topics of the ROS infrastructure, left out by ``--all``.
INFRASTRUCTURE_TOPICS = frozenset({"/rosout", "/parameter_events"})


def _subscription_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """A QoS that matches every offered profile and keeps what the strictest of them keeps."""
    transient = all(profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for profile in offered)
    reliable = all(profile.reliability == ReliabilityPolicy.RELIABLE for profile in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


class RecorderNode(Node):
    """Subscribes to topics as they appear and writes every message to a :class:`RecordingWriter`."""

    def __init__(self, writer: RecordingWriter, topics: Sequence[str], record_all: bool, discovery_period: float,
                 flush_interval: float, context: Context | None = None):
        super().__init__("icl_recorder", context=context)
        self.writer = writer
        self.wanted = tuple(topics)
        self.record_all = record_all
        self._recorded: dict[str, object] = {}
        self.create_timer(discovery_period, self._discover)
        self.create_timer(flush_interval, self.writer.flush)
        self._discover()
        what = "all topics" if record_all else ", ".join(self.wanted)
        self.get_logger().info(f"recording {what} to {writer.path}")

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
                self.get_logger().warning(f"topic {topic} has several types {types}; recording {types[0]}")
            self._subscribe(topic, types[0], [info.qos_profile for info in publishers])

    def _subscribe(self, topic: str, type_name: str, offered: Sequence[QoSProfile]) -> None:
        try:
            msg_type = message_class(type_name)
            qos = _subscription_qos(offered)
            durability = "transient_local" if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
            self.writer.add_topic(topic, type_name, durability)
        except (ValueError, FileNotFoundError) as error:
            self.get_logger().error(f"cannot record {topic}: {clip(str(error))}")
            self._recorded[topic] = None  # do not retry every period
            return
        self._recorded[topic] = self.create_subscription(
            msg_type, topic, functools.partial(self._on_message, topic), qos, raw=True
        )
        self.get_logger().info(f"subscribed to {topic} [{type_name}]")

    def _on_message(self, topic: str, cdr: bytes, info: dict) -> None:
        self.writer.write(topic, cdr, time.time_ns(), info.get("source_timestamp"))


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """The recorder's command line; ROS arguments in ``argv`` are checked and left out."""
    parser = argparse.ArgumentParser(prog="icl record", description="Record ROS 2 topics to an MCAP file (profile ros2, CDR).")
    parser.add_argument("topics", nargs="*", help=f"topics to record (default: {' '.join(DEFAULT_TOPICS)})")
    parser.add_argument("-o", "--output", required=True, type=Path, help="MCAP file to write (must not exist)")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic except /rosout and /parameter_events")
    parser.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd", help="chunk compression (default zstd)")
    parser.add_argument("--chunk-size", type=int, default=1024 * 1024, help="bytes of messages per chunk (default 1 MiB)")
    parser.add_argument("--flush-interval", type=float, default=1.0, help="seconds after which an open chunk is closed and written (default 1)")
    parser.add_argument("--discovery-period", type=float, default=0.5, help="seconds between looks for new topics (default 0.5)")
    try:
        own_argv = without_ros_args(argv)
    except ValueError as error:
        parser.error(str(error))
    args = parser.parse_args(own_argv)
    try:
        if args.output.exists() or args.output.is_symlink():
            parser.error(f"output file {args.output} exists; choose a new name")
        if not args.output.parent.is_dir():
            parser.error(f"output folder {args.output.parent} does not exist; create it or choose another -o")
    except OSError as error:  # e.g. a name too long for the file system
        parser.error(f"cannot use output file {args.output}: {error.strerror}")
    for option in ("chunk_size", "flush_interval", "discovery_period"):
        if not getattr(args, option) > 0:
            parser.error(f"--{option.replace('_', '-')} must be positive, got {getattr(args, option)}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM, then finish the file (summary, footer)."""
    full_argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(full_argv)
    try:
        writer = RecordingWriter(args.output, WriterOptions(chunk_size=args.chunk_size, compression=args.compression))
    except FileExistsError:  # created (or a symlink planted) since parse_args looked
        print(f"icl record: output file {args.output} appeared after it was checked; nothing written to it, "
              "choose a new name", file=sys.stderr)
        return 2
    except (OSError, ValueError) as error:
        print(f"icl record: {error}", file=sys.stderr)
        return 2
    topics = args.topics or DEFAULT_TOPICS
    try:
        status = run_node(lambda: RecorderNode(writer, topics, args.all, args.discovery_period, args.flush_interval),
                          "icl record", full_argv)
    finally:
        writer.close()
    print(f"icl record: wrote {writer.message_count} messages on {len(writer.topics)} topics to {args.output}")
    return status


if __name__ == "__main__":
    sys.exit(main())

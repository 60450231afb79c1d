"""``icl replay run.mcap``: republish a recording with its original timing.

Each channel gets a publisher of the type its schema names (``sensor_msgs/msg/Image`` ->
``sensor_msgs.msg.Image``); the recorded CDR bytes are published as they are, message ``i`` at
``(log_time_i - log_time_0) / rate`` seconds after the start. Topics that were transient-local
when recorded are republished transient-local. ``--loop`` starts over after the last message.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from icl_bringup.mcap_io import RecordedMessage, iter_records, message_class
from icl_instruction_node.ros_common import without_ros_args


def _publisher_qos(durability: str) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local" else DurabilityPolicy.VOLATILE,
    )


class ReplayNode(Node):
    """Publishers for the topics of a recording."""

    def __init__(self, messages: Sequence[RecordedMessage]):
        super().__init__("icl_replay")
        self.publishers_by_topic = {}
        for message in messages:
            if message.topic not in self.publishers_by_topic:
                msg_type = message_class(message.type_name)
                self.publishers_by_topic[message.topic] = self.create_publisher(msg_type, message.topic, _publisher_qos(message.durability))

    def all_subscribed(self) -> bool:
        """True once every topic has at least one subscriber."""
        return all(publisher.get_subscription_count() > 0 for publisher in self.publishers_by_topic.values())

    def wait_for_delivery(self, timeout_s: float) -> None:
        """Wait (up to ``timeout_s`` per topic) until subscribers acknowledged every reliable message."""
        for publisher in self.publishers_by_topic.values():
            publisher.wait_for_all_acked(Duration(seconds=timeout_s))

    def publish(self, message: RecordedMessage) -> None:
        """Publish one recorded message's CDR bytes on its topic."""
        self.publishers_by_topic[message.topic].publish(message.cdr)


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """The replay command line; ROS arguments in ``argv`` are checked and left out."""
    parser = argparse.ArgumentParser(prog="icl replay", description="Republish an MCAP recording with its timing.")
    parser.add_argument("recording", type=Path, help="MCAP file written by icl record (or ros2 bag -s mcap)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor: 2 plays twice as fast (default 1)")
    parser.add_argument("--loop", action="store_true", help="start again after the last message until stopped")
    parser.add_argument("--topics", nargs="+", help="replay only these topics")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                        help="wait up to SECONDS until every topic has a subscriber before starting (default 0)")
    try:
        own_argv = without_ros_args(argv)
    except ValueError as error:
        parser.error(str(error))
    args = parser.parse_args(own_argv)
    if not args.rate > 0:
        parser.error(f"--rate must be positive, got {args.rate}")
    if not args.wait_for_subscribers >= 0:
        parser.error(f"--wait-for-subscribers must be 0 or more seconds, got {args.wait_for_subscribers}")
    try:
        is_file = args.recording.is_file()
    except OSError as error:  # e.g. a name too long for the file system
        parser.error(f"cannot read recording {args.recording}: {error.strerror}")
    if not is_file:
        parser.error(f"no such recording: {args.recording}")
    return args


def load_messages(recording: Path, topics: Sequence[str] | None) -> list[RecordedMessage]:
    """The messages of ``recording`` (only those on ``topics`` if given), in log-time order.

    Raises ValueError when the file cannot be read as a recording, or holds nothing to replay
    (naming the topics it does hold).
    """
    try:
        everything = list(iter_records(recording))
    except OSError as error:
        raise ValueError(f"cannot read {recording}: {error.strerror or error}") from error
    messages = [m for m in everything if topics is None or m.topic in topics]
    if not messages:
        held = sorted({m.topic for m in everything})
        what = f"none on {', '.join(topics)}; it holds {', '.join(held)}" if held and topics else "no messages"
        raise ValueError(f"{recording} holds nothing to replay ({what})")
    return sorted(messages, key=lambda message: message.log_time_ns)


class _StopFlag:
    """Set by SIGINT/SIGTERM."""

    def __init__(self) -> None:
        self.requested = False
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._request)

    def _request(self, signum: int, frame: object) -> None:
        self.requested = True


def _play(node: ReplayNode, executor: SingleThreadedExecutor, messages: Sequence[RecordedMessage], rate: float, stop: _StopFlag) -> int:
    """Publish ``messages`` once with their timing; return how many were published."""
    start_wall = time.monotonic()
    start_log = messages[0].log_time_ns
    for count, message in enumerate(messages):
        due = start_wall + (message.log_time_ns - start_log) / 1e9 / rate
        while not stop.requested and time.monotonic() < due:
            executor.spin_once(timeout_sec=min(0.05, max(0.0, due - time.monotonic())))
        if stop.requested:
            return count
        node.publish(message)
    return len(messages)


def main(argv: Sequence[str] | None = None) -> int:
    """Replay the recording (once, or until stopped with ``--loop``)."""
    full_argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(full_argv)
    try:
        messages = load_messages(args.recording, args.topics)
    except ValueError as error:
        print(f"icl replay: {error}", file=sys.stderr)
        return 1
    stop = _StopFlag()
    rclpy.init(args=["replay", *full_argv], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        node = ReplayNode(messages)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + args.wait_for_subscribers
        while not stop.requested and time.monotonic() < deadline and not node.all_subscribed():
            executor.spin_once(timeout_sec=0.05)
        published = 0
        while not stop.requested:
            published += _play(node, executor, messages, args.rate, stop)
            if not args.loop:
                break
        node.get_logger().info(f"published {published} messages on {len(node.publishers_by_topic)} topics")
        node.wait_for_delivery(timeout_s=2.0)
        node.destroy_node()
    except ValueError as error:
        print(f"icl replay: {error}", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

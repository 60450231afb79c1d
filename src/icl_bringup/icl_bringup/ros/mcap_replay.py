"""``icl replay run.mcap``: republish a recording with its original timing.

Each channel gets a publisher of the type its schema names (``sensor_msgs/msg/Image`` ->
``sensor_msgs.msg.Image``); the recorded CDR bytes are published as they are, message ``i`` at
``(log_time_i - log_time_0) / rate`` seconds after the start. Topics that were transient-local
when recorded are republished transient-local. ``--loop`` starts over after the last message.

A recording may come from anyone: a schema whose package is not an installed ROS message package
is refused before anything is imported (:func:`~icl_bringup.ros.mcap_io.message_class`), and a
message whose CDR does not deserialize as its type is skipped and counted (``--raw`` publishes
it unchanged).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from icl_bringup.ros.mcap_io import RecordedMessage, iter_records, message_class
from icl_common.ros.nodes import run_node, without_ros_args


def _publisher_qos(durability: str) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local" else DurabilityPolicy.VOLATILE,
    )


class ReplayNode(Node):
    """Publishes a recording's messages with their timing: message ``i`` at ``(log_time_i -
    log_time_0) / rate`` seconds after the start, once every topic has a subscriber or
    ``wait_for_subscribers`` seconds have passed; ``finished()`` after the last one (never with
    ``loop``, which starts over)."""

    def __init__(self, messages: Sequence[RecordedMessage], channels: dict[str, tuple[type, str]], rate: float,
                 loop: bool, wait_for_subscribers: float) -> None:
        super().__init__("icl_replay")
        self.messages = messages
        self.rate = rate
        self.loop = loop
        self.publishers_by_topic = {topic: self.create_publisher(msg_type, topic, _publisher_qos(durability))
                                    for topic, (msg_type, durability) in channels.items()}
        self.published = 0
        self._next = 0  # index of the next message to publish
        self._start: float | None = None  # time.monotonic() of the current pass's start
        self._wait_deadline = time.monotonic() + wait_for_subscribers
        self._timer = self.create_timer(0.05, self._tick)

    def all_subscribed(self) -> bool:
        """True once every topic has at least one subscriber."""
        return all(publisher.get_subscription_count() > 0 for publisher in self.publishers_by_topic.values())

    def finished(self) -> bool:
        """True once the last message is out (without ``loop``)."""
        return self._timer.is_canceled()

    def _tick(self) -> None:
        """Publish the messages that are due, then set the timer to the next one's time."""
        if self._start is None:
            if not self.all_subscribed() and time.monotonic() < self._wait_deadline:
                return
            self._start = time.monotonic()
        first = self.messages[0].log_time_ns
        while True:
            message = self.messages[self._next]
            wait = self._start + (message.log_time_ns - first) / 1e9 / self.rate - time.monotonic()
            if wait > 0:
                break
            self.publishers_by_topic[message.topic].publish(message.cdr)
            self.published += 1
            self._next = (self._next + 1) % len(self.messages)
            if self._next == 0:  # the end of a pass
                if not self.loop:
                    self._timer.cancel()
                    return
                self._start, wait = time.monotonic(), 0.0
                break  # let the executor look at signals between passes
        self._timer.timer_period_ns = max(1, int(wait * 1e9))
        self._timer.reset()

    def on_shutdown(self) -> None:
        """Log what was published and wait (up to 2 s per topic) until subscribers acknowledged it."""
        self.get_logger().info(f"published {self.published} messages on {len(self.publishers_by_topic)} topics")
        for publisher in self.publishers_by_topic.values():
            publisher.wait_for_all_acked(Duration(seconds=2.0))


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """The replay command line; ROS arguments in ``argv`` are checked and left out."""
    parser = argparse.ArgumentParser(prog="icl replay", description="Republish an MCAP recording with its timing.")
    parser.add_argument("recording", type=Path, help="MCAP file written by icl record (or ros2 bag -s mcap)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor: 2 plays twice as fast (default 1)")
    parser.add_argument("--loop", action="store_true", help="start again after the last message until stopped")
    parser.add_argument("--topics", nargs="+", help="replay only these topics")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                        help="wait up to SECONDS until every topic has a subscriber before starting (default 0)")
    parser.add_argument("--raw", action="store_true",
                        help="publish every message's bytes unchanged, also those that do not deserialize "
                             "as their type")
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


def channels_of(messages: Sequence[RecordedMessage]) -> dict[str, tuple[type, str]]:
    """Topic -> (message class, durability) of the recorded messages; ValueError names a type
    that is not installed."""
    channels: dict[str, tuple[type, str]] = {}
    for message in messages:
        if message.topic not in channels:
            channels[message.topic] = (message_class(message.type_name), message.durability)
    return channels


def deserializable(messages: Sequence[RecordedMessage], channels: dict[str, tuple[type, str]],
                   recording: Path) -> list[RecordedMessage]:
    """The messages whose CDR deserializes as their topic's type; the others are skipped and their
    number (with the first one's topic and log time) said on stderr. ValueError when none is left."""
    kept, skipped = [], []
    for message in messages:
        try:
            deserialize_message(message.cdr, channels[message.topic][0])
        except _rclpy.RMWError:
            skipped.append(message)
            continue
        kept.append(message)
    if skipped:
        first = skipped[0]
        print(f"icl replay: skipped {len(skipped)} of {len(messages)} messages whose CDR does not deserialize as "
              f"their type (the first on {first.topic} at log time {first.log_time_ns}); --raw publishes them",
              file=sys.stderr)
    if not kept:
        raise ValueError(f"{recording} holds nothing to replay (no message deserializes as its type)")
    return kept


def main(argv: Sequence[str] | None = None) -> int:
    """Replay the recording (once, or until stopped with ``--loop``)."""
    full_argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(full_argv)
    try:
        messages = load_messages(args.recording, args.topics)
        channels = channels_of(messages)
        if not args.raw:
            messages = deserializable(messages, channels, args.recording)
    except ValueError as error:
        print(f"icl replay: {error}", file=sys.stderr)
        return 1
    return run_node(lambda: ReplayNode(messages, channels, args.rate, args.loop, args.wait_for_subscribers),
                    "icl replay", full_argv)


if __name__ == "__main__":
    sys.exit(main())

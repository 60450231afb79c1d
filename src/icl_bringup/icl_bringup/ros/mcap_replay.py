"""``icl replay run.mcap`` (or a bag folder): republish a recording with its original timing.

Each channel gets a publisher of the type its schema names (``sensor_msgs/msg/Image`` ->
``sensor_msgs.msg.Image``) and, as ``ros2 bag play``, the QoS its publishers offered when it was
recorded (``offered_qos_profiles``: a latched topic is republished transient-local, a best-effort
camera best-effort); the recorded CDR bytes are published as they are, message ``i`` at
``(log_time_i - log_time_0) / rate`` seconds after the start. ``--loop`` starts over after the
last message. A bag folder is read through its ``metadata.yaml``; without a usable one (a recorder
that was killed writes none) the folder's ``.mcap`` files are read, with a note on stderr.

A recording may come from anyone: a schema whose package is not an installed ROS message package
is refused before anything is imported (:func:`~icl_bringup.ros.mcap_io.message_class`), and a
message whose CDR does not deserialize as its type is skipped and counted (``--raw`` publishes
it unchanged).
"""
from __future__ import annotations

import argparse
import sys
import time
from enum import Enum
from pathlib import Path
from typing import Sequence

from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.interfaces import Qos, QosTime

from icl_bringup.ros.mcap_io import RecordedMessage, bag_files, iter_records, message_class
from icl_common.ros.nodes import run_node, without_ros_args

#: Messages each replay publisher keeps (for a late transient-local subscriber, and for bursts).
REPLAY_DEPTH = 100
#: What a topic recorded without QoS profiles is republished with (this replay's rule before them).
DEFAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REPLAY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def _duration(span: QosTime) -> Duration:
    """A recorded sec/nsec duration; rmw's infinity (and anything longer) is rclpy's ``Infinite``."""
    return Duration(nanoseconds=min(span.sec * 10**9 + span.nsec, 2**63 - 1))


def _policy(kind: type[Enum], member: Enum) -> Enum:
    """The rclpy policy of a recorded one (same rmw number); system default for one rclpy lacks
    or ``unknown``."""
    try:
        policy = kind(member.value)
    except ValueError:
        return kind.SYSTEM_DEFAULT
    return kind.SYSTEM_DEFAULT if policy.name == "UNKNOWN" else policy


def _profile_of(offer: Qos) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REPLAY_DEPTH,
                      reliability=_policy(ReliabilityPolicy, offer.reliability),
                      durability=_policy(DurabilityPolicy, offer.durability),
                      deadline=_duration(offer.deadline), lifespan=_duration(offer.lifespan),
                      liveliness=_policy(LivelinessPolicy, offer.liveliness),
                      liveliness_lease_duration=_duration(offer.liveliness_lease_duration),
                      avoid_ros_namespace_conventions=offer.avoid_ros_namespace_conventions)


def publisher_qos(topic: str, offers: Sequence[Qos]) -> QoSProfile:
    """rosbag2 play's offer for a topic recorded with ``offers`` (``adapt_offer_to_recorded_offers``):
    the recorded publishers' QoS when they agree on what matching depends on (reliability,
    durability, deadline, liveliness and its lease), with a keep-last history of
    :data:`REPLAY_DEPTH`; :data:`DEFAULT_QOS` when nothing was recorded or they disagree (said on
    stderr)."""
    if len({(o.reliability, o.durability, o.deadline, o.liveliness, o.liveliness_lease_duration) for o in offers}) > 1:
        print(f"icl replay: the recorded publishers of {topic} offered different QoS; republishing it "
              "reliable and volatile", file=sys.stderr)
        return DEFAULT_QOS
    return _profile_of(offers[0]) if offers else DEFAULT_QOS


class ReplayNode(Node):
    """Publishes a recording's messages with their timing: message ``i`` at ``(log_time_i -
    log_time_0) / rate`` seconds after the start, once every topic has a subscriber or
    ``wait_for_subscribers`` seconds have passed; ``finished()`` after the last one (never with
    ``loop``, which starts over)."""

    def __init__(self, messages: Sequence[RecordedMessage], channels: dict[str, tuple[type, QoSProfile]], rate: float,
                 loop: bool, wait_for_subscribers: float) -> None:
        super().__init__("icl_replay")
        self.messages = messages
        self.rate = rate
        self.loop = loop
        self.publishers_by_topic = {topic: self.create_publisher(msg_type, topic, qos)
                                    for topic, (msg_type, qos) in channels.items()}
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
    parser = argparse.ArgumentParser(prog="icl replay", description="Republish an MCAP recording or a rosbag2 bag folder with its timing and QoS.")
    parser.add_argument("recording", type=Path,
                        help="MCAP file or bag folder written by icl record (or ros2 bag record -s mcap)")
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
        exists = args.recording.is_file() or args.recording.is_dir()
    except OSError as error:  # e.g. a name too long for the file system
        parser.error(f"cannot read recording {args.recording}: {error.strerror}")
    if not exists:
        parser.error(f"no such recording: {args.recording}")
    return args


def recording_files(recording: Path) -> list[Path]:
    """The MCAP files of ``recording``: the file itself, or a bag folder's (:func:`bag_files`, whose
    note on a missing or unusable metadata.yaml goes to stderr)."""
    if not recording.is_dir():
        return [recording]
    files, note = bag_files(recording)
    if note:
        print(f"icl replay: {note}", file=sys.stderr)
    return files


def load_messages(recording: Path, topics: Sequence[str] | None) -> list[RecordedMessage]:
    """The messages of ``recording`` (an MCAP file or a bag folder; only those on ``topics`` if
    given), in log-time order.

    Raises ValueError when it cannot be read as a recording, or holds nothing to replay (naming
    the topics it does hold).
    """
    try:
        everything = [message for path in recording_files(recording) for message in iter_records(path)]
    except OSError as error:
        raise ValueError(f"cannot read {recording}: {error.strerror or error}") from error
    messages = [m for m in everything if topics is None or m.topic in topics]
    if not messages:
        held = sorted({m.topic for m in everything})
        what = f"none on {', '.join(topics)}; it holds {', '.join(held)}" if held and topics else "no messages"
        raise ValueError(f"{recording} holds nothing to replay ({what})")
    return sorted(messages, key=lambda message: message.log_time_ns)


def channels_of(messages: Sequence[RecordedMessage]) -> dict[str, tuple[type, QoSProfile]]:
    """Topic -> (message class, publisher QoS from the recorded offers, :func:`publisher_qos`) of the
    recorded messages; ValueError names a type that is not installed."""
    channels: dict[str, tuple[type, QoSProfile]] = {}
    for message in messages:
        if message.topic not in channels:
            channels[message.topic] = (message_class(message.type_name), publisher_qos(message.topic, message.offered_qos))
    return channels


def deserializable(messages: Sequence[RecordedMessage], channels: dict[str, tuple[type, QoSProfile]],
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

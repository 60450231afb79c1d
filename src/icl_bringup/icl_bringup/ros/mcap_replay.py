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
it unchanged, except an empty one: Fast DDS delivers no empty sample and holds back every later
sample of its writer). Reading is bounded (:func:`~icl_bringup.ros.mcap_io.iter_records`: chunks
and messages over their size bounds are skipped and counted), at most :data:`MAX_REPLAY_BYTES` of
messages are loaded, topics of the ROS infrastructure and names that are no topic names are not
replayed, and a recorded gap longer than :data:`MAX_GAP_S` (after ``--rate``) is shortened to it,
with a note. The exit status is 1 where subscribers did not acknowledge what was published.
"""
from __future__ import annotations

import argparse
import sys
import time
from enum import Enum
from pathlib import Path
from typing import Sequence

from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.interfaces import Qos, QosTime

from icl_bringup.ros.mcap_io import (INFRASTRUCTURE_TOPICS, ReadReport, RecordedMessage, bag_files, iter_records,
                                     message_class)
from icl_common.core.log_text import clip
from icl_common.ros.nodes import deserialized, run_node, without_ros_args

#: Messages each replay publisher keeps (for a late transient-local subscriber, and for bursts).
REPLAY_DEPTH = 100
#: The ``--rate`` range: from a thousandth of the recorded speed to a thousand times it.
RATE_RANGE = (1e-3, 1e3)
#: The longest ``--wait-for-subscribers`` (seconds).
MAX_WAIT_FOR_SUBSCRIBERS = 3600.0
#: The longest wait between two messages (seconds, after ``--rate``): a longer recorded gap is
#: shortened to this, with a note.
MAX_GAP_S = 60.0
#: The most message bytes a replay loads (it sorts a recording by log time in memory); replay a
#: larger recording a few ``--topics`` at a time.
MAX_REPLAY_BYTES = 2 * 1024**3
#: The CDR encapsulation header every serialized message starts with; a shorter payload is no message.
CDR_HEADER_BYTES = 4
#: How long the replay waits, when it is done, until its subscribers acknowledged everything (s;
#: longer than Fast DDS's heartbeat period of 3 s, after which a reader acknowledges at the latest).
ACK_TIMEOUT_S = 5.0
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
        self.exit_code = 0
        self.offsets = schedule(messages, rate)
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
        while True:
            message = self.messages[self._next]
            wait = self._start + self.offsets[self._next] - time.monotonic()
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
        """Log what was published and wait (up to :data:`ACK_TIMEOUT_S` in all) until subscribers
        acknowledged it; a topic whose subscribers did not is an error (exit status 1)."""
        self.get_logger().info(f"published {self.published} messages on {len(self.publishers_by_topic)} topics")
        deadline = time.monotonic() + ACK_TIMEOUT_S
        unacknowledged = [topic for topic, publisher in self.publishers_by_topic.items()
                          if not publisher.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))]
        if unacknowledged:
            self.exit_code = 1
            self.get_logger().error(f"the subscribers of {clip(', '.join(unacknowledged))} did not acknowledge "
                                    f"every message within {ACK_TIMEOUT_S:.0f} s: they may not have received them")


def schedule(messages: Sequence[RecordedMessage], rate: float) -> list[float]:
    """Seconds after the start at which each of ``messages`` (in log-time order) is published:
    ``(log_time_i - log_time_0) / rate``, with every gap between two messages longer than
    :data:`MAX_GAP_S` shortened to it (their number said on stderr)."""
    offsets, shortened = [0.0], 0
    for before, after in zip(messages, messages[1:]):
        gap = (after.log_time_ns - before.log_time_ns) / 1e9 / rate
        if gap > MAX_GAP_S:
            gap, shortened = MAX_GAP_S, shortened + 1
        offsets.append(offsets[-1] + gap)
    if shortened:
        print(f"icl replay: shortened {shortened} gaps between messages longer than {MAX_GAP_S:.0f} s "
              f"(at --rate {rate:g}) to {MAX_GAP_S:.0f} s", file=sys.stderr)
    return offsets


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
    if not RATE_RANGE[0] <= args.rate <= RATE_RANGE[1]:
        parser.error(f"--rate must be between {RATE_RANGE[0]:g} and {RATE_RANGE[1]:g}, got {args.rate}")
    if not 0 <= args.wait_for_subscribers <= MAX_WAIT_FOR_SUBSCRIBERS:
        parser.error(f"--wait-for-subscribers must be 0 to {MAX_WAIT_FOR_SUBSCRIBERS:.0f} seconds, "
                     f"got {args.wait_for_subscribers}")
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


def replayable_topic(topic: str) -> str | None:
    """Why ``topic`` (a recorded channel's name) is not replayed, or None: it must be a full ROS
    topic name and not one of the ROS infrastructure's, which every node publishes itself."""
    if topic in INFRASTRUCTURE_TOPICS:
        return "ROS infrastructure topics"
    try:
        validate_full_topic_name(topic)
    except (InvalidTopicNameException, ValueError, TypeError):
        return "channels whose name is no full ROS topic name"
    return None


def load_messages(recording: Path, topics: Sequence[str] | None) -> list[RecordedMessage]:
    """The messages of ``recording`` (an MCAP file or a bag folder; only those on ``topics`` if
    given), in log-time order. What reading skipped (:class:`ReadReport`), topics that are not
    replayed (:func:`replayable_topic`) and a read that stopped early are said on stderr.

    Raises ValueError when it cannot be read as a recording, holds more than
    :data:`MAX_REPLAY_BYTES` of wanted messages, or holds nothing to replay (naming the topics it
    does hold).
    """
    report = ReadReport()
    messages: list[RecordedMessage] = []
    held: set[str] = set()
    loaded = 0
    try:
        for path in recording_files(recording):
            for message in iter_records(path, report):
                held.add(message.topic)
                if topics is not None and message.topic not in topics:
                    continue
                refused = replayable_topic(message.topic)
                if refused is not None:
                    report.skipped[f"messages on {refused} ({clip(message.topic, 60)}, ...)"] += 1
                    continue
                loaded += len(message.cdr)
                if loaded > MAX_REPLAY_BYTES:
                    raise ValueError(f"{recording} holds more than {MAX_REPLAY_BYTES} bytes of messages"
                                     f"{' on the wanted topics' if topics else ''}; replay a few --topics at a time")
                messages.append(message)
    except OSError as error:
        raise ValueError(f"cannot read {recording}: {error.strerror or error}") from error
    for note in report.notes():
        print(f"icl replay: {note}", file=sys.stderr)
    if not messages:
        shown = sorted(clip(topic, 60) for topic in held)[:20]
        what = f"none on {clip(', '.join(topics))}; it holds {', '.join(shown)}" if held and topics else "no messages"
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
                   recording: Path, raw: bool = False) -> list[RecordedMessage]:
    """The messages whose CDR deserializes as their topic's type (``raw``: every message with at
    least a CDR header); the others are skipped and their number (with the first one's topic and
    log time) said on stderr. ValueError when none is left."""
    kept, skipped = [], []
    for message in messages:
        ok = len(message.cdr) >= CDR_HEADER_BYTES if raw else deserialized(message.cdr, channels[message.topic][0]) is not None
        (kept if ok else skipped).append(message)
    what = ("shorter than a CDR header (Fast DDS delivers no empty sample, nor any later one of its writer)" if raw
            else "whose CDR does not deserialize as their type")
    if skipped:
        first = skipped[0]
        print(f"icl replay: skipped {len(skipped)} of {len(messages)} messages {what} (the first on "
              f"{clip(first.topic)} at log time {first.log_time_ns}){'' if raw else '; --raw publishes them'}",
              file=sys.stderr)
    if not kept:
        raise ValueError(f"{recording} holds nothing to replay (no message {'holds a CDR header' if raw else 'deserializes as its type'})")
    return kept


def main(argv: Sequence[str] | None = None) -> int:
    """Replay the recording (once, or until stopped with ``--loop``)."""
    full_argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(full_argv)
    try:
        messages = load_messages(args.recording, args.topics)
        channels = channels_of(messages)
        messages = deserializable(messages, channels, args.recording, raw=args.raw)
    except ValueError as error:
        print(f"icl replay: {error}", file=sys.stderr)
        return 1
    return run_node(lambda: ReplayNode(messages, channels, args.rate, args.loop, args.wait_for_subscribers),
                    "icl replay", full_argv)


if __name__ == "__main__":
    sys.exit(main())

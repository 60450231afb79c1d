"""``icl instruct "<instruction>"``: publish an instruction and print the plan that comes back.

Waits (spinning, no sleeps) until an instruction node is matched on ``/instruction`` and on its
two reply topics, publishes once, then waits for the plan whose ``text`` is this instruction or
the error about it. Matched means that this publisher has matched every subscription of
``/instruction`` the graph shows, among them one of the node that publishes the plans: another
subscriber (a recorder) matched first is not enough, or the instruction could go to it alone.
``--namespace /r1`` talks to the graph of a robot started in that namespace (``--ros-args -r
__ns:=/r1``): relative topic names resolve under it, as the nodes' own do.
Exit codes: 0 plan printed, 1 the node rejected the instruction (message on stderr), 2 bad
arguments, 3 no instruction node answered within ``--timeout`` seconds.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from typing import Callable, Sequence

from rclpy.exceptions import InvalidNamespaceException, InvalidTopicNameException
from rclpy.expand_topic_name import expand_topic_name
from rclpy.qos import DurabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.validate_namespace import validate_namespace
from rclpy.validate_topic_name import validate_topic_name
from std_msgs.msg import String

from icl_common.core import json_text
from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS, ContextNode
from icl_instruction_node.core.parse_cli import add_output_options, format_plan
from icl_instruction_node.core.parser import check_length
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_instruction_node.ros.instruction_node import InstructionNodeConfig

EXIT_REJECTED = 1
EXIT_NO_ANSWER = 3
#: The node name the graph gives an endpoint before discovery has told its node's name.
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"


@dataclass
class Reply:
    """What came back for our instruction: a plan or an error message."""

    plan: Plan | None = None
    error: str | None = None


def _positive_seconds(value: str) -> float:
    """argparse type of ``--timeout``: a positive number of seconds."""
    try:
        seconds = float(value)
    except ValueError:
        seconds = float("nan")
    if not seconds > 0:
        raise argparse.ArgumentTypeError(f"timeout must be a positive number of seconds, got {value!r}")
    return seconds


def _instruction(value: str) -> str:
    """argparse type of the instruction: refused here when the node would refuse it for its length."""
    try:
        check_length(value)
    except InstructionError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return value


def _checked_name(name: str, typed: str, validate: Callable[[str], object], error: type[Exception],
                  kind: str) -> str:
    """``name`` if ``validate`` takes it, else argparse's error naming what the user ``typed`` with
    rclpy's reason (its first line)."""
    try:
        validate(name)
    except error as problem:
        reason = str(problem).splitlines()[0].removeprefix(f"Invalid {kind}: ").rstrip(":")
        raise argparse.ArgumentTypeError(f"bad {kind} {typed!r}: {reason}") from problem
    return name


def _topic_name(value: str) -> str:
    """argparse type of the ``--*-topic`` options: a valid ROS 2 topic name."""
    return _checked_name(value, value, validate_topic_name, InvalidTopicNameException, "topic name")


def _namespace(value: str) -> str:
    """argparse type of ``--namespace``: a valid ROS 2 namespace (a leading ``/`` is added, as for a node)."""
    namespace = value if value.startswith("/") else f"/{value}"
    return _checked_name(namespace, value, validate_namespace, InvalidNamespaceException, "namespace")


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    topics = InstructionNodeConfig()
    parser = argparse.ArgumentParser(
        prog="icl instruct", description="Publish an instruction and print the plan the instruction node returns."
    )
    parser.add_argument("instruction", type=_instruction, help="the instruction text (quote it)")
    parser.add_argument("--timeout", type=_positive_seconds, default=10.0, help="seconds to wait in all (default 10)")
    parser.add_argument("--instruction-topic", type=_topic_name, default=topics.instruction_topic)
    parser.add_argument("--stages-topic", type=_topic_name, default=topics.stages_topic)
    parser.add_argument("--error-topic", type=_topic_name, default=topics.error_topic)
    parser.add_argument("--namespace", type=_namespace, default="/",
                        help="namespace of the instruction node; relative topic names resolve under it (default /)")
    add_output_options(parser)
    return parser.parse_args(argv)


class InstructClient(ContextNode):
    """A short-lived node (on the environment's ROS domain) that sends one instruction and collects
    the reply about it."""

    def __init__(self, args: argparse.Namespace):
        super().__init__(f"icl_instruct_{os.getpid()}")
        self.instruction = args.instruction
        self.reply = Reply()
        #: the three topics resolved in ``--namespace`` (this node itself stays in the root namespace)
        self.topics = tuple(expand_topic_name(topic, self.node.get_name(), args.namespace)
                            for topic in (args.instruction_topic, args.stages_topic, args.error_topic))
        instruction_topic, stages_topic, error_topic = self.topics
        self.publisher = self.node.create_publisher(String, instruction_topic, COMMAND_QOS)
        self.plans = self.node.create_subscription(String, stages_topic, self._on_plan, LATCHED_QOS)
        self.errors = self.node.create_subscription(String, error_topic, self._on_error, LATCHED_QOS)

    def _on_plan(self, message: String) -> None:
        try:
            plan = Plan.from_json(message.data)
        except InstructionError:
            return
        if plan.text == self.instruction.strip():
            self.reply.plan = plan

    def _on_error(self, message: String) -> None:
        try:
            data = json_text.loads(message.data, "instruction error")
        except ValueError:  # anyone may publish there: bad JSON, huge ints, deep nesting
            return
        if isinstance(data, dict) and data.get("text") == self.instruction:
            self.reply.error = str(data.get("error"))

    def connected(self) -> bool:
        """True once an instruction node is matched on the request and both reply topics: the
        publisher has matched every subscription of the instruction topic in the graph (that our
        QoS can match), one of them the instruction node's (it publishes on the plan topic)."""
        if self.plans.get_publisher_count() == 0 or self.errors.get_publisher_count() == 0:
            return False
        instruction_topic, stages_topic, _ = self.topics
        answering = {_node_of(info) for info in self.node.get_publishers_info_by_topic(stages_topic)}
        readers = [_node_of(info) for info in self.node.get_subscriptions_info_by_topic(instruction_topic)
                   if info.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL]  # never matches our writer
        return (None not in readers and any(reader in answering for reader in readers)
                and self.publisher.get_subscription_count() >= len(readers))

    def answered(self) -> bool:
        """True once the plan of, or the error about, our instruction has arrived."""
        return self.reply.plan is not None or self.reply.error is not None


def _node_of(info: TopicEndpointInfo) -> tuple[str, str] | None:
    """(namespace, name) of an endpoint's node; None while discovery has not told its name yet."""
    if info.node_name == UNKNOWN_NODE_NAME:
        return None
    return info.node_namespace, info.node_name


def main(argv: Sequence[str] | None = None) -> int:
    """Send the instruction, print the plan (stdout) or the error (stderr)."""
    args = _parse_args(argv)
    deadline = time.monotonic() + args.timeout
    client = InstructClient(args)
    try:
        try:
            client.spin_until(client.connected, args.timeout, "an instruction node")
        except TimeoutError:
            print(
                f"error: no instruction node on {' / '.join(client.topics)} "
                f"after {args.timeout:g} s; start one with 'icl instruction' "
                f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})",
                file=sys.stderr,
            )
            return EXIT_NO_ANSWER
        client.publisher.publish(String(data=args.instruction))
        try:
            client.spin_until(client.answered, max(0.0, deadline - time.monotonic()), "the answer")
        except TimeoutError:
            print(f"error: the instruction node did not answer within {args.timeout:g} s", file=sys.stderr)
            return EXIT_NO_ANSWER
    finally:
        client.close()
    if client.reply.plan is None:
        print(f"error: {client.reply.error}", file=sys.stderr)
        return EXIT_REJECTED
    print(format_plan(client.reply.plan, args.stages))
    return 0


if __name__ == "__main__":
    sys.exit(main())

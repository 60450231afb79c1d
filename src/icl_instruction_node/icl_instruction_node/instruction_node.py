"""The ``icl_instruction`` node: instruction text in, plan JSON out (latched).

Subscribes ``/instruction`` (std_msgs/String). A parsable instruction publishes
``Plan.to_json()`` on ``/instruction/stages``; one that does not parse publishes nothing there,
logs the error and publishes ``{"text": <instruction>, "error": <message>}`` on
``/instruction/error``. Both outputs are transient-local (LATCHED_QOS): a node that starts later
still gets the last plan, and a client can match a reply to its request by ``text``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Sequence

from rclpy.node import Node
from std_msgs.msg import String

from icl_instruction_node import topics
from icl_instruction_node.parser import parse_instruction
from icl_instruction_node.plan import InstructionError
from icl_instruction_node.ros_common import COMMAND_QOS, LATCHED_QOS, declare_config, run_node

NODE_NAME = "icl_instruction"


@dataclass(frozen=True)
class InstructionNodeConfig:
    """The node's parameters (these defaults are the ROS parameter defaults)."""

    instruction_topic: str = topics.INSTRUCTION_TOPIC
    stages_topic: str = topics.STAGES_TOPIC
    error_topic: str = topics.INSTRUCTION_ERROR_TOPIC


def error_message(text: str, error: str) -> str:
    """The JSON payload of ``/instruction/error`` for ``text``."""
    return json.dumps({"text": text, "error": error})


class InstructionNode(Node):
    """Parses every instruction it receives and publishes the plan or the error."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.config = declare_config(self, InstructionNodeConfig)
        self._plans = self.create_publisher(String, self.config.stages_topic, LATCHED_QOS)
        self._errors = self.create_publisher(String, self.config.error_topic, LATCHED_QOS)
        self.create_subscription(String, self.config.instruction_topic, self._on_instruction, COMMAND_QOS)

    def _on_instruction(self, message: String) -> None:
        try:
            plan = parse_instruction(message.data)
        except InstructionError as error:
            self.get_logger().error(f"instruction {ascii(message.data[:200])} rejected: {error}")
            self._errors.publish(String(data=error_message(message.data, str(error))))
            return
        self.get_logger().info(f"plan of {plan.text!r}: {len(plan.subtasks)} subtasks, stages {list(plan.stages)}")
        self._plans.publish(String(data=plan.to_json()))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM (``ros2 run icl_instruction_node instruction_node``).

    A bad parameter (wrong type, bad topic name) exits with status 2 and a message naming it.
    """
    return run_node(InstructionNode, "instruction_node", argv)

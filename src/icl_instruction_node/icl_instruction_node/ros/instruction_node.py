"""The ``icl_instruction`` node: instruction text in, plan JSON out (latched).

Subscribes ``/instruction`` (std_msgs/String). A parsable instruction publishes
``Plan.to_json()`` on ``/instruction/stages``; one that does not parse publishes nothing there,
logs the error and publishes ``{"text": <instruction>, "error": <message>}`` on
``/instruction/error``. Both outputs are transient-local (LATCHED_QOS): a node that starts later
still gets the last plan, and a client can match a reply to its request by ``text``.

An instruction over ``MAX_LENGTH`` (1,000) characters is refused before it is parsed; an error
echoes at most that many characters of the text. Instructions are read keep-all (EVENT_QOS), so
none is dropped at this node's queue and every one taken is answered; those a sender's writer
dropped before delivery DDS reports lost, and the node counts them and publishes
``{"text": null, "error": "N instructions were lost ...", "dropped": <count so far>}`` on
``/instruction/error``. A message that is not a std_msgs/String (its CDR does not deserialize)
is counted as dropped too, with ``{"text": null, "error": "a message of N bytes on ... is not a
std_msgs/String; dropped", "dropped": <count so far>}``, and the sender's later messages are
taken as before. (A sender that publishes an empty sample stalls its own writer in Fast DDS:
none of its later samples reach any reader, so there is nothing here to count.)
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Sequence

from rclpy.context import Context
from rclpy.event_handler import QoSMessageLostInfo, SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import String

from icl_common.core import topics
from icl_common.core.log_text import clip
from icl_common.core.parameters import parameter
from icl_instruction_node.core.parser import MAX_LENGTH, check_length, parse_instruction
from icl_instruction_node.core.plan import InstructionError
from icl_common.ros.nodes import EVENT_QOS, LATCHED_QOS, create_checked_subscription, declare_config, run_node

NODE_NAME = "icl_instruction"


@dataclass(frozen=True)
class InstructionNodeConfig:
    """The node's parameters (these defaults are the ROS parameter defaults)."""

    instruction_topic: str = parameter(topics.INSTRUCTION_TOPIC, "instructions in (std_msgs/String, read keep-all)")
    stages_topic: str = parameter(topics.STAGES_TOPIC, "plans out (std_msgs/String, plan JSON, latched)")
    error_topic: str = parameter(topics.INSTRUCTION_ERROR_TOPIC,
                                 "what could not be parsed, and lost instructions, out (std_msgs/String JSON, latched)")


def error_message(text: str | None, error: str, **extra: Any) -> str:
    """The JSON payload of ``/instruction/error`` about ``text`` (None: about no one instruction)."""
    return json.dumps({"text": text, "error": error, **extra})


class InstructionNode(Node):
    """Parses every instruction it takes and publishes the plan or the error; counts the lost ones."""

    def __init__(self, context: Context | None = None) -> None:
        super().__init__(NODE_NAME, context=context)
        self.config = declare_config(self, InstructionNodeConfig)
        self.answered = 0
        self.lost = 0  # what DDS reported lost before delivery
        self.malformed = 0  # messages taken that are no std_msgs/String
        self._plans = self.create_publisher(String, self.config.stages_topic, LATCHED_QOS)
        self._errors = self.create_publisher(String, self.config.error_topic, LATCHED_QOS)
        create_checked_subscription(self, String, self.config.instruction_topic, self._on_instruction, EVENT_QOS,
                                    self._on_malformed, SubscriptionEventCallbacks(message_lost=self._on_lost))

    @property
    def dropped(self) -> int:
        """Instructions that got no answer: those DDS lost and the messages that were no String."""
        return self.lost + self.malformed

    def _on_instruction(self, message: String) -> None:
        self.answered += 1
        text = message.data
        try:
            check_length(text)  # before anything reads the text
            plan = parse_instruction(text)
        except InstructionError as error:
            self.get_logger().error(f"instruction '{clip(text)}' rejected: {clip(str(error))}")
            self._errors.publish(String(data=error_message(text[:MAX_LENGTH], str(error))))
            return
        self.get_logger().info(f"plan of '{clip(plan.text)}': {plan.n_stages} subtasks")
        self._plans.publish(String(data=plan.to_json()))

    def _on_lost(self, info: QoSMessageLostInfo) -> None:
        """DDS says instructions were lost on their way here (a sender's writer dropped them)."""
        self.lost = info.total_count
        self._report_dropped(f"{info.total_count_change} instructions were lost before this node could take them (overload)")

    def _on_malformed(self, size: int) -> None:
        """A message on the instruction topic whose CDR is no std_msgs/String."""
        self.malformed += 1
        topic = self.resolve_topic_name(self.config.instruction_topic)
        self._report_dropped(f"a message of {size} bytes on {topic} is not a std_msgs/String; dropped")

    def _report_dropped(self, error: str) -> None:
        self.get_logger().warning(f"{error}; {self.dropped} dropped in all")
        self._errors.publish(String(data=error_message(None, error, dropped=self.dropped)))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM (``ros2 run icl_instruction_node instruction_node``).

    A bad parameter (wrong type, bad topic name) exits with status 2 and a message naming it.
    """
    return run_node(InstructionNode, "instruction_node", argv)

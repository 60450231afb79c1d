"""The instruction node in its own process, on real rclpy: latched plans, errors, parameters."""
from __future__ import annotations

import json

import pytest
from std_msgs.msg import String

from icl_common.core import topics
from icl_instruction_node.core.parser import MAX_LENGTH, parse_instruction
from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS
from ros_harness import NodeProcess, TestClient

pytestmark = pytest.mark.ros

PAPER_EXAMPLE = "Find the bread, take it, go to the fridge, and place the bread inside."
TIMEOUT = 30.0
BAD_INPUTS = {
    "": "empty instruction",
    "   \t ": "empty instruction",
    "find the bread " * 80: "instruction too long: 1200 characters",
    "the bread and the fridge": "has no verb",
    "take it": "'it' in clause 'take it' refers to nothing",
    "find the br\u00e9ad": "unsupported character '\\xe9'",
    "find the bread \U0001f35e": "unsupported character '\\U0001f35e'",
    '{"text": "find the bread"}': "looks like JSON",
    "slice it": "unsupported verb 'slice'",
}


class Topics:
    """The test's end of the node's three topics, collecting what arrives."""

    def __init__(self, client: TestClient, instruction: str = topics.INSTRUCTION_TOPIC,
                 stages: str = topics.STAGES_TOPIC, error: str = topics.INSTRUCTION_ERROR_TOPIC):
        self.client = client
        self.plans: list[dict] = []
        self.errors: list[dict] = []
        self.publisher = client.node.create_publisher(String, instruction, COMMAND_QOS)
        self.collect(error, self.errors)
        self.collect(stages, self.plans)

    def collect(self, topic: str, into: list[dict]) -> None:
        """Append the JSON messages of ``topic`` (including the latched one) to ``into``."""
        self.client.node.create_subscription(String, topic, lambda m: into.append(json.loads(m.data)), LATCHED_QOS)

    def send(self, text: str) -> None:
        """Publish ``text`` once the node subscribes to it."""
        self.client.spin_until(lambda: self.publisher.get_subscription_count() > 0, TIMEOUT, "the node's subscription")
        self.publisher.publish(String(data=text))


def test_plan_is_latched_and_bad_input_gives_errors(ros_domain: int, ros_client: TestClient) -> None:
    with NodeProcess("instruction_node", ros_domain) as node:
        endpoints = Topics(ros_client)
        endpoints.send(PAPER_EXAMPLE)
        ros_client.spin_until(lambda: endpoints.plans, TIMEOUT, "the plan")
        assert endpoints.plans[-1] == parse_instruction(PAPER_EXAMPLE).to_dict()

        for text, message in BAD_INPUTS.items():
            endpoints.send(text)
            echoed = text[:MAX_LENGTH]  # an error quotes at most MAX_LENGTH characters of the instruction
            ros_client.spin_until(lambda: any(e["text"] == echoed for e in endpoints.errors), TIMEOUT, f"error for {text!r}")
            error = next(e for e in endpoints.errors if e["text"] == echoed)
            assert message in error["error"]
            assert node.alive()
        assert len(endpoints.plans) == 1  # nothing on /instruction/stages for bad input

        late: list[dict] = []  # a subscriber that joins after everything gets the last good plan
        endpoints.collect(topics.STAGES_TOPIC, late)
        ros_client.spin_until(lambda: late, TIMEOUT, "the latched plan")
        assert late == [parse_instruction(PAPER_EXAMPLE).to_dict()]

        endpoints.send("find the mug, take it")  # still answers after bad input
        ros_client.spin_until(lambda: len(endpoints.plans) == 2, TIMEOUT, "the second plan")
        assert endpoints.plans[-1]["stages"] == ["find the mug", "find the mug, take it"]
        assert "config:" in node.log() and "rejected" in node.log()


def test_topics_are_parameters(ros_domain: int, ros_client: TestClient) -> None:
    args = ["--ros-args", "-p", "instruction_topic:=/robot", "-p", "stages_topic:=/robot/stages"]
    args += ["-p", "error_topic:=/robot/error"]
    with NodeProcess("instruction_node", ros_domain, args):
        endpoints = Topics(ros_client, "/robot", "/robot/stages", "/robot/error")
        endpoints.send("go to the sink")
        ros_client.spin_until(lambda: endpoints.plans, TIMEOUT, "the plan on /robot/stages")
        assert endpoints.plans[0]["subtasks"] == [{"verb": "goto", "object": "sink", "receptacle": None, "relation": None}]
        endpoints.send("slice it")
        ros_client.spin_until(lambda: endpoints.errors, TIMEOUT, "the error on /robot/error")
        assert "unsupported verb 'slice'" in endpoints.errors[0]["error"]


@pytest.mark.parametrize(("command", "parameter", "named"), [
    (("instruction_node",), "error_topic:=5", "'error_topic' to '5' of type 'INTEGER', expecting type 'STRING'"),
    (("icl", "instruction"), "stages_topic:=/not a topic", "'/not a topic'"),
])
def test_a_bad_parameter_stops_the_node_with_a_message_naming_it(ros_domain: int, command: tuple[str, ...],
                                                                 parameter: str, named: str) -> None:
    import subprocess

    from icl_common.core.processes import ros_environment
    from ros_harness import VENV_BIN

    result = subprocess.run([str(VENV_BIN / command[0]), *command[1:], "--ros-args", "-p", parameter],
                            env=ros_environment(ros_domain), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "\ninstruction_node: " in "\n" + result.stderr and named in result.stderr
    assert "Traceback" not in result.stderr

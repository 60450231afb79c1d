"""Namespaces: every node's topic and service names are relative, so ``--ros-args -r __ns:=/r1``
(or a launch namespace) moves its whole graph, and two robots share one ROS domain without a
message crossing over. In the root namespace the names are DESIGN.md's (tests/test_catalogue.py).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
from typing import Any, Callable, Iterator

import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import String

from icl_common.core import topics
from icl_common.ros.nodes import COMMAND_QOS
from icl_instruction_node.core.parser import parse_instruction
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path
from policy_fixtures import greedy_rollout, ros_args, states_of
from ros_harness import NodeProcess, TestClient, collect, node_in_process, resolved, wait_for_subscribers

pytestmark = pytest.mark.ros
SHIPPED = shipped_checkpoint_path()
#: Names every rclpy node has outside its namespace (rcl's own).
INFRASTRUCTURE = {"/rosout", "/parameter_events"}
#: namespace -> (instruction, sim seed): the shipped policy solves each in a few steps in process
#: (find the bread from seed 6: 15 steps; find the bowl from seed 1: 7 steps; the test checks it first,
#: so a retrained model that cannot fails here naming the start, and the seeds are chosen again).
ROBOTS = {"/r1": ("find the bread", 6), "/r2": ("find the bowl", 1)}
MAX_STEPS = 40
#: Every document of a run, including the latched one sent before the subscription matched.
DEEP_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The root-namespace names of DESIGN.md's graph with their message types (none may get traffic).
ROOT_TOPICS = {topics.CAMERA_TOPIC: Image, topics.ODOM_TOPIC: Odometry, topics.SIM_STATE_TOPIC: String,
               topics.CMD_VEL_TOPIC: Twist, topics.INSTRUCTION_TOPIC: String, topics.STAGES_TOPIC: String,
               topics.INSTRUCTION_ERROR_TOPIC: String, topics.POLICY_STATUS_TOPIC: String}


def _name_fields(config: Any) -> dict[str, str]:
    """The topic and service names of a node config (its string fields named ``*_topic``, ``*_service``)."""
    return {field.name: getattr(config, field.name) for field in dataclasses.fields(config)
            if field.name.endswith(("_topic", "_service")) and isinstance(getattr(config, field.name), str)}


def _config_classes() -> list[type]:
    from icl_instruction_node.ros.instruction_node import InstructionNodeConfig
    from icl_policy_node.core.policy_config import PolicyNodeConfig
    from icl_policy_node.ros.trainer_node import TrainerNodeConfig
    from icl_sim_node.core.sim_config import SimNodeConfig

    return [SimNodeConfig, InstructionNodeConfig, PolicyNodeConfig, TrainerNodeConfig]


def test_every_node_s_default_names_are_relative() -> None:
    for config_class in _config_classes():
        names = _name_fields(config_class())
        assert names, config_class
        absolute = {field: name for field, name in names.items() if name.startswith(("/", "~"))}
        assert not absolute, f"{config_class.__name__}: these would not move with a namespace: {absolute}"


def _endpoint_names(node: Any) -> set[str]:
    """Every topic and service name ``node`` publishes, subscribes, serves or calls, resolved (rclpy
    keeps a service's name as it was given)."""
    services = {node.resolve_service_name(endpoint.srv_name) for endpoint in (*node.clients, *node.services)}
    return {p.topic_name for p in node.publishers} | {s.topic_name for s in node.subscriptions} | services


def _assert_all_under(node: Any, namespace: str) -> None:
    names = _endpoint_names(node) - INFRASTRUCTURE
    assert node.get_namespace() == namespace
    assert {name for name in names if not name.startswith(namespace + "/")} == set(), "left in another namespace"
    expected = {resolved(name, namespace) for name in _name_fields(node.config).values()}
    assert expected <= names, f"{type(node).__name__} does not use {sorted(expected - names)}"


def _sim(context: Any) -> Any:
    from icl_sim_node.ros.sim_node import SimNode

    return SimNode(context=context)


def _instruction(context: Any) -> Any:
    from icl_instruction_node.ros.instruction_node import InstructionNode

    return InstructionNode(context=context)


def _policy(context: Any) -> Any:
    from icl_policy_node.ros.policy_node import PolicyNode

    return PolicyNode(context=context)


@pytest.mark.parametrize("make_node", [_sim, _instruction, _policy], ids=["sim", "instruction", "policy"])
def test_a_node_started_in_a_namespace_has_all_its_names_there(ros_domain: int,
                                                               make_node: Callable[[Any], Any]) -> None:
    extra = ("-p", "image_size:=16") if make_node is _sim else ()
    with node_in_process(ros_domain, make_node, "-r", "__ns:=/r1/arm", *extra) as node:
        _assert_all_under(node, "/r1/arm")


@contextlib.contextmanager
def _trainer_in(namespace: str, domain_id: int) -> Iterator[Any]:
    """The ROS trainer (ros backend) built, not started, on the default context in ``namespace``."""
    import rclpy

    from icl_policy_node.ros.trainer_node import TrainerNode

    rclpy.init(args=["trainer", "--ros-args", "--log-level", "fatal", "-r", f"__ns:={namespace}",
                     "-p", "backend:=ros", "-p", "instruction_from_topic:=true"], domain_id=domain_id)
    try:
        node = TrainerNode()
        try:
            yield node
        finally:
            node.on_shutdown()
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_the_ros_trainer_started_in_a_namespace_has_all_its_names_there(ros_domain: int) -> None:
    with _trainer_in("/r2", ros_domain) as trainer:
        names = _endpoint_names(trainer) - INFRASTRUCTURE
        assert trainer.get_namespace() == "/r2" and all(name.startswith("/r2/") for name in names), names
        expected = {resolved(name, "/r2") for name in _name_fields(trainer.config).values()}
        assert expected <= names, sorted(expected - names)


def _status(messages: list) -> list[dict[str, Any]]:
    return [json.loads(message.data) for message in messages]


def _loaded(messages: list) -> bool:
    """Whether a policy's ``/policy/status`` messages say it loaded its checkpoint."""
    return any(status["checkpoint_loads"] == 1 for status in _status(messages))


@pytest.mark.skipif(not SHIPPED.is_file(), reason=f"the shipped checkpoint {SHIPPED} is not there yet")
@pytest.mark.slow
@pytest.mark.timeout(150)
def test_two_robots_in_one_domain_each_follow_their_own_instruction(ros_domain: int, ros_client: TestClient) -> None:
    from icl_policy_node.core.checkpoint import load_checkpoint

    trained = load_checkpoint(SHIPPED).config
    solved = {ns: greedy_rollout(SHIPPED, seed, text, MAX_STEPS) for ns, (text, seed) in ROBOTS.items()}
    assert all(solved.values()), f"the shipped policy does not solve every robot's task in process (choose other seeds in ROBOTS): {solved}"
    root = {name: collect(ros_client, msg_type, resolved(name)) for name, msg_type in ROOT_TOPICS.items()}
    states = {ns: collect(ros_client, String, resolved(topics.SIM_STATE_TOPIC, ns), DEEP_QOS) for ns in ROBOTS}
    status = {ns: collect(ros_client, String, resolved(topics.POLICY_STATUS_TOPIC, ns), DEEP_QOS) for ns in ROBOTS}
    instruction = {ns: ros_client.node.create_publisher(String, resolved(topics.INSTRUCTION_TOPIC, ns), COMMAND_QOS)
                   for ns in ROBOTS}
    with contextlib.ExitStack() as stack:
        for namespace, (_, seed) in ROBOTS.items():
            remap = ["-r", f"__ns:={namespace}"]
            sim_args = ros_args(seed=seed, layout=trained.task.layout, image_size=trained.task.image_size) + remap
            stack.enter_context(NodeProcess("sim_node", ros_domain, sim_args))
            stack.enter_context(NodeProcess("instruction_node", ros_domain, ["--ros-args", *remap]))
            stack.enter_context(NodeProcess("policy_node", ros_domain, ros_args(max_steps=MAX_STEPS) + remap))
        ros_client.spin_until(lambda: all(_loaded(status[ns]) for ns in ROBOTS), 90,
                              "both policies to load the shipped checkpoint")
        for namespace, (text, _) in ROBOTS.items():
            wait_for_subscribers(ros_client, instruction[namespace])
            instruction[namespace].publish(String(data=text))

        def finished(namespace: str) -> bool:
            documents = _status(status[namespace])
            tasks = [s.task for s in states_of(states[namespace]) if s.task is not None]
            return bool(documents and tasks) and documents[-1]["done"] and documents[-1]["step"] > 0 and tasks[-1].done

        ros_client.spin_until(lambda: all(finished(ns) for ns in ROBOTS), 60, "both policies and sims to end the task")
        publishers = {name: sorted(f"{info.node_namespace}/{info.node_name}"
                                   for info in ros_client.node.get_publishers_info_by_topic(resolved(name)))
                      for name in ROOT_TOPICS}
        assert {name: nodes for name, nodes in publishers.items() if nodes} == {}, "publishers in the root namespace"
    for namespace, (text, _) in ROBOTS.items():
        plan = parse_instruction(text)
        tasks = [s.task for s in states_of(states[namespace]) if s.task is not None]
        assert tasks and all(task.plan == plan for task in tasks), f"{namespace}'s sim saw another plan"
        assert tasks[-1].success, (namespace, tasks[-1])
        documents = _status(status[namespace])
        assert {d["stage_text"] for d in documents} <= {None, plan.model_text}, f"{namespace}'s policy ran another plan"
        assert documents[-1]["reason"] == "success", (namespace, documents[-1])
        actions = [s for s in states_of(states[namespace]) if s.event == "action"]
        assert len(actions) == documents[-1]["step"], f"{namespace}'s sim acted on a command its policy did not send"
    assert {name: len(messages) for name, messages in root.items() if messages} == {}, "traffic in the root namespace"

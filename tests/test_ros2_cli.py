"""The launched graph answers the ``ros2`` CLI as a ROS 2 user types it.

One ``ros2 launch icl_bringup icl.launch.py`` with its defaults (the colcon install of
tests/test_colcon_build.py sourced, a ROS domain of this module's own) serves every test:
``ros2 topic list/echo/pub`` and ``ros2 service call`` against it, the robot moving after an
instruction, a bad instruction answered on the error topic. Skips where the ``ros2`` CLI is absent.
"""
from __future__ import annotations

import json
from typing import Iterator

import pytest

from icl_common.core import topics
from ros_harness import next_domain_id
from test_colcon_build import colcon_install, echo_once, launched, ros2, ros2_cli, sourced_environment, until

pytestmark = [pytest.mark.slow, pytest.mark.ros]


def absolute(name: str) -> str:
    """A default topic or service name as it resolves in the root namespace."""
    return "/" + name.lstrip("/")


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """The environment of a shell where ``ros2 launch icl_bringup icl.launch.py`` runs, once the
    sim and the policy publish."""
    ros2_cli()
    environment = sourced_environment(colcon_install(tmp_path_factory), next_domain_id())
    wanted = {absolute(topics.SIM_STATE_TOPIC), absolute(topics.POLICY_STATUS_TOPIC)}
    with launched(environment):
        until(lambda: ros2(environment, "topic", "list", "--no-daemon", "--spin-time", "3").stdout, lambda out: wanted <= set(out.split()),
              60, f"{sorted(wanted)} in ros2 topic list")
        yield environment


def publish_instruction(environment: dict[str, str], text: str) -> None:
    published = ros2(environment, "topic", "pub", "--once", absolute(topics.INSTRUCTION_TOPIC), "std_msgs/msg/String",
                     json.dumps({"data": text}), timeout=60)
    assert published.returncode == 0, published.stdout + published.stderr


def listed(environment: dict[str, str], verb: str, expected: set[str]) -> str:
    """``ros2 <verb> list -t`` once it names every entry of ``expected`` (one call's discovery can
    miss endpoints that the next one sees)."""
    return until(lambda: ros2(environment, verb, "list", "--no-daemon", "--spin-time", "3", "-t").stdout,
                 lambda out: expected <= set(out.splitlines()), 30, f"{sorted(expected)} in ros2 {verb} list")


def test_topic_and_service_lists_show_the_design_graph_with_its_types(graph: dict[str, str]) -> None:
    listed(graph, "topic", {f"{absolute(name)} [{type_name}]" for name, type_name in [
        (topics.CAMERA_TOPIC, "sensor_msgs/msg/Image"), (topics.ODOM_TOPIC, "nav_msgs/msg/Odometry"),
        (topics.SIM_STATE_TOPIC, "std_msgs/msg/String"), (topics.CMD_VEL_TOPIC, "geometry_msgs/msg/Twist"),
        (topics.INSTRUCTION_TOPIC, "std_msgs/msg/String"), (topics.STAGES_TOPIC, "std_msgs/msg/String"),
        (topics.INSTRUCTION_ERROR_TOPIC, "std_msgs/msg/String"), (topics.POLICY_STATUS_TOPIC, "std_msgs/msg/String")]})
    listed(graph, "service", {f"{absolute(topics.GRIPPER_SERVICE)} [std_srvs/srv/SetBool]",
                              f"{absolute(topics.SIM_RESET_SERVICE)} [std_srvs/srv/Trigger]"})


def test_sim_reset_starts_a_new_episode(graph: dict[str, str]) -> None:
    before = echo_once(graph, absolute(topics.SIM_STATE_TOPIC))
    reset = ros2(graph, "service", "call", absolute(topics.SIM_RESET_SERVICE), "std_srvs/srv/Trigger", timeout=60)
    assert "success=True" in reset.stdout, reset.stdout + reset.stderr
    after = echo_once(graph, absolute(topics.SIM_STATE_TOPIC))
    assert after["step"] > before["step"] and after["episode"] > before["episode"], (before, after)


def test_gripper_refuses_to_place_with_an_empty_hand(graph: dict[str, str]) -> None:
    called = ros2(graph, "service", "call", absolute(topics.GRIPPER_SERVICE), "std_srvs/srv/SetBool", "{data: false}",
                  timeout=60)
    assert "success=False" in called.stdout and "hand empty" in called.stdout, called.stdout + called.stderr


def test_a_bad_instruction_is_answered_on_the_error_topic(graph: dict[str, str]) -> None:
    publish_instruction(graph, "fly to the moon")
    answer = until(lambda: json.dumps(echo_once(graph, absolute(topics.INSTRUCTION_ERROR_TOPIC))),
                   lambda out: json.loads(out)["text"] == "fly to the moon", 30, "the error of 'fly to the moon'")
    assert "fly" in json.loads(answer)["error"]


def test_the_default_launch_moves_the_robot_on_an_instruction(graph: dict[str, str]) -> None:
    first = echo_once(graph, absolute(topics.SIM_STATE_TOPIC))

    def status_of_the_plan() -> str:
        status = echo_once(graph, absolute(topics.POLICY_STATUS_TOPIC))
        if status["stage_text"] != "find the bread":  # the instruction was lost to discovery: send it again
            publish_instruction(graph, "find the bread")
        return json.dumps(status)

    publish_instruction(graph, "find the bread")
    status = json.loads(until(status_of_the_plan, lambda out: json.loads(out)["done"], 90,
                              "the policy to finish 'find the bread'"))
    assert status["step"] > 0 and status["checkpoint_loads"] == 1, status
    state = echo_once(graph, absolute(topics.SIM_STATE_TOPIC))
    assert state["step"] > first["step"] and "find the bread" in json.dumps(state["task"]), state

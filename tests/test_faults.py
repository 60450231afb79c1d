"""Fault tests: a node gets a flood of malformed input and must still be alive and answering.

One test per node; each builds its malformed inputs with a seeded generator from the helpers
below, sends them through real ROS, then checks that the node process runs and still does its
job. To add a node (e.g. the policy node with images of wrong sizes and encodings), write a
``test_<node>_survives_malformed_input`` that starts it with :class:`NodeProcess` and uses
:class:`FaultInput` / :func:`send_all`.
"""
from __future__ import annotations

import json
import random
from dataclasses import dataclass
from typing import Callable

import pytest

pytestmark = pytest.mark.ros

SEED = 20261213
N_INPUTS = 1200
#: Values that must never move the robot or stop the node (NaN, inf) or are clamped (huge).
NON_FINITE = (float("nan"), float("inf"), float("-inf"))
HUGE = (1e308, -1e308, 1.7976931348623157e308, -3.4e38, 1e12)
#: Plans the sim node must reject with an error event: bad JSON, bad fields, objects the tiny
#: layout lacks (kettle, mug, ...), verbs nobody supports, and JSON nested too deep to parse.
GARBAGE_PLANS = (
    "", "{", "null", "[]", "42", '"find the bread"', '{"text": 1}', '{"subtasks": [], "stages": []}',
    json.dumps({"text": "slice the bread", "stages": ["slice the bread"],
                "subtasks": [{"verb": "slice", "object": "bread"}]}),
    json.dumps({"text": "find the banana", "stages": ["find the banana"], "subtasks": [{"verb": "find", "object": "banana"}]}),
    json.dumps({"text": "find the kettle", "stages": ["find the kettle"], "subtasks": [{"verb": "find", "object": "kettle"}]}),
    json.dumps({"text": "put the mug in the fridge", "stages": ["put the mug in the fridge"],
                "subtasks": [{"verb": "place", "object": "mug", "receptacle": "fridge", "relation": "in"}]}),
    json.dumps({"text": "x", "stages": ["x"], "subtasks": [{"verb": "place", "object": "bread", "receptacle": None}]}),
    json.dumps({"text": "x", "stages": ["x"], "subtasks": "find the bread"}),
    json.dumps({"text": "x", "stages": 3, "subtasks": [{"verb": "find", "object": ["bread"]}]}),
    json.dumps({"text": ["x"], "stages": [None], "subtasks": [{"verb": None, "object": {"a": 1}}]}),
    "[" * 100_000,
    "\x00\u202e\uffff\U0001f35e" * 1000,
    "x" * 200_000,
)


def malformed_twist(rng: random.Random):
    """A Twist with a NaN/inf component somewhere, or huge finite speeds."""
    from geometry_msgs.msg import Twist

    twist = Twist()
    components = [(twist.linear, axis) for axis in "xyz"] + [(twist.angular, axis) for axis in "xyz"]
    vector, axis = rng.choice(components)
    setattr(vector, axis, rng.choice(NON_FINITE + HUGE))
    if rng.random() < 0.5:
        twist.linear.x = rng.choice(HUGE)
    return twist


@dataclass(frozen=True)
class FaultInput:
    """One input to send; ``answered`` says whether the node must publish a reply to it."""

    send: Callable[[], object]
    answered: bool


def send_all(client, inputs: list[FaultInput], replies: Callable[[], int], timeout: float = 10.0) -> tuple[int, list]:
    """Send each input; after one that must be answered, wait until the node's reply count has caught up.

    Pacing on the replies keeps every input in the node's short queues (nothing is dropped by
    QoS before the node sees it), so the final count is exact. Returns the number of inputs that
    must be answered and the futures of the service calls among them.
    """
    expected, futures = 0, []
    for item in inputs:
        result = item.send()
        if result is not None:
            futures.append(result)
        if item.answered:
            expected += 1
            client.spin_until(lambda: replies() >= expected, timeout, f"the reply to input {expected}")
    return expected, futures


def test_sim_node_survives_malformed_input(ros_domain: int, ros_client) -> None:
    from std_msgs.msg import String
    from std_srvs.srv import SetBool, Trigger

    from icl_sim_node.core.sim_config import SimNodeConfig
    from icl_sim_node.core.sim_state import SimState
    from icl_sim_node.core.twist_motion import check_twist, discrete_primitive
    from ros_harness import NodeProcess, connect_sim

    rng = random.Random(SEED)
    args = ["--ros-args", "-p", "layout:=tiny", "-p", "image_size:=32"]
    with NodeProcess("sim_node", ros_domain, args) as sim:
        endpoints = connect_sim(ros_client)
        images, states, latest = endpoints.images, endpoints.states, endpoints.latest
        cmd_vel, plans, gripper, reset = endpoints.cmd_vel, endpoints.plans, endpoints.gripper, endpoints.reset

        def one_input() -> FaultInput:
            draw = rng.random()
            if draw < 0.75:
                twist = malformed_twist(rng)
                check = check_twist((twist.linear.x, twist.linear.y, twist.linear.z),
                                    (twist.angular.x, twist.angular.y, twist.angular.z), SimNodeConfig())
                moves = check.rejected is None and discrete_primitive(check.linear_x, check.angular_z) is not None
                return FaultInput(lambda: cmd_vel.publish(twist), answered=moves)
            if draw < 0.87:
                plan = String(data=rng.choice(GARBAGE_PLANS))
                return FaultInput(lambda: plans.publish(plan), answered=True)
            if draw < 0.97:
                request = SetBool.Request(data=rng.random() < 0.5)
                return FaultInput(lambda: gripper.call_async(request), answered=True)
            return FaultInput(lambda: reset.call_async(Trigger.Request()), answered=True)

        start_step = latest().step

        def replies() -> int:  # documents since the sync probe's answer
            return latest().step - start_step

        inputs = [one_input() for _ in range(N_INPUTS)]
        answered, futures = send_all(ros_client, inputs, replies)
        assert replies() == answered, "every finite input was handled once and every NaN/inf one ignored"
        ros_client.spin_until(lambda: all(f.done() for f in futures), 10, "the last service answers")
        assert all(f.result().message for f in futures), "every gripper/reset answer says what happened"

        assert sim.alive(), sim.log()
        frames_before = len(images)
        answer = ros_client.call(reset, Trigger.Request())
        assert answer.success, answer.message
        ros_client.spin_until(lambda: len(images) > frames_before, 15, "a new frame after the final reset")
        ros_client.spin_until(lambda: latest().event == "reset", 15, "the reset state")
        events = {SimState.from_json(m.data).event for m in states}
        assert "plan_error" in events
        assert "non-finite component ignored" in sim.log()

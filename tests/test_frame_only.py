"""Camera mode (``mode:=camera``): the policy acts on camera frames alone, without ``/sim/state``.

The pacing and episode rules are rclpy-free (:class:`FramePacer`, :class:`EpisodeTracker` with
``verified=False``); the node is checked with its callbacks called directly, and in its own
process driven by a plain best-effort camera publisher (rclpy's sensor-data profile).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from icl_instruction_node.core.parser import PAPER_PLAN
from icl_policy_node.core.policy_config import PolicyNodeConfig
from icl_policy_node.core.policy_episode import EpisodeTracker, FramePacer
from icl_sim_node.core.sim_state import SimState

SIZE = 128  # the shipped checkpoint's camera size
#: Stage 1 of the paper's plan: only motions (forward, left, right), so every action is a Twist.
PLAN = PAPER_PLAN.stage(0)


def test_the_pacer_acts_once_per_new_frame_and_never_twice_on_one() -> None:
    pacer: FramePacer[str] = FramePacer(min_period=0.0)
    assert pacer.wait_time(0.0) == math.inf, "no frame yet"
    assert pacer.add_frame((1, 0), "a")
    assert pacer.wait_time(0.0) == 0.0 and pacer.pending == "a"
    pacer.acted(0.0)
    assert pacer.wait_time(5.0) == math.inf, "acted on: wait for the next frame"
    assert not pacer.add_frame((1, 0), "a again"), "the same stamp again is the same frame"
    assert pacer.wait_time(5.0) == math.inf
    assert pacer.add_frame((2, 0), "b") and pacer.add_frame((3, 0), "c")
    assert pacer.pending == "c", "the newest frame since the last action"


def test_the_pacer_keeps_the_minimum_period_between_actions() -> None:
    pacer: FramePacer[str] = FramePacer(min_period=1.0)
    pacer.add_frame((1, 0), "a")
    assert pacer.wait_time(10.0) == 0.0, "the first action waits for nothing"
    pacer.acted(10.0)
    pacer.add_frame((2, 0), "b")
    assert pacer.wait_time(10.25) == pytest.approx(0.75)
    assert pacer.wait_time(11.0) == 0.0


@pytest.mark.parametrize("period", [-0.1, math.nan, math.inf])
def test_a_bad_minimum_period_is_refused(period: float) -> None:
    with pytest.raises(ValueError, match="min_action_period"):
        FramePacer(period)


def test_an_unverified_tracker_acts_without_the_sim_and_ends_at_max_steps_or_a_new_plan() -> None:
    tracker = EpisodeTracker(max_steps=3, verified=False)
    assert not tracker.ready_to_act(), "no plan yet"
    tracker.set_plan(PAPER_PLAN)
    for _ in range(3):
        assert tracker.ready_to_act(), "nothing answers an action, so nothing is in flight"
        tracker.count_action()
        assert tracker.in_flight == 0
    assert tracker.done and tracker.reason == "max_steps" and not tracker.ready_to_act()
    tracker.set_plan(PAPER_PLAN.stage(0))
    assert tracker.ready_to_act() and tracker.step == 0 and tracker.episodes == 2


def test_the_sim_mode_tracker_still_waits_for_the_sim() -> None:
    tracker = EpisodeTracker(max_steps=3)
    tracker.set_plan(PAPER_PLAN)
    assert not tracker.ready_to_act(), "sim mode: no document of the sim verifying the plan yet"
    tracker.on_sim_state(SimState(1, "reset", 1))
    assert not tracker.ready_to_act()


@pytest.mark.parametrize(("change", "named"), [
    ({"mode": "teleop"}, "mode 'teleop' is not supported; choose one of sim, camera"),
    ({"camera_qos": "fast"}, "camera_qos 'fast' is not supported; choose one of auto, sensor_data, reliable, latched"),
    ({"min_action_period": -1.0}, "min_action_period must be in [0, 3600], got -1.0"),
])
def test_bad_camera_mode_parameters_are_refused_by_name(change: dict, named: str) -> None:
    with pytest.raises(ValueError) as error:
        PolicyNodeConfig(**change)
    assert str(error.value) == named


def _frame(sec: int, value: int = 0):
    from sensor_msgs.msg import Image

    from icl_policy_node.core.commands import image_fields

    message = Image(**image_fields(np.full((SIZE, SIZE, 3), value, np.uint8)))
    message.header.stamp.sec = sec
    return message


@pytest.mark.ros
def test_the_node_in_camera_mode_acts_on_each_new_frame_and_says_it_verifies_nothing(ros_domain: int) -> None:
    from std_msgs.msg import String

    from icl_policy_node.ros.policy_node import PolicyNode
    from ros_harness import capture_publishers, node_in_process

    with node_in_process(ros_domain, PolicyNode, "-p", "mode:=camera", "-p", "min_action_period:=0.0",
                         "-p", "max_steps:=3") as node:
        published = capture_publishers(node)
        assert not [s for s in node.subscriptions if s.topic_name.endswith("sim/state")], "no /sim/state in camera mode"
        node._on_image(_frame(1))
        assert not published["/cmd_vel"], "no plan yet"
        node._on_plan(String(data=PLAN.to_json()))
        assert len(published["/cmd_vel"]) == 1, "the frame that came before the plan is acted on"
        node._on_image(_frame(1))
        assert len(published["/cmd_vel"]) == 1, "the same frame again: no action"
        node._on_image(_frame(2, 40))
        node._on_image(_frame(3, 80))
        statuses = [json.loads(m.data) for m in published["/policy/status"]]
        assert statuses[-1]["step"] == 3 and statuses[-1]["done"] and statuses[-1]["reason"] == "max_steps"
        assert (statuses[-1]["mode"], statuses[-1]["verified"]) == ("camera", False)
        assert len(published["/cmd_vel"]) == 4 and published["/cmd_vel"][-1].linear.x == 0.0, "3 actions, then stop"
        node._on_image(_frame(4))
        assert len(published["/cmd_vel"]) == 4, "the episode is over until the next plan"
        node._on_plan(String(data=PLAN.to_json()))
        assert len(published["/cmd_vel"]) == 5, "a new plan: a new episode on the newest frame"


@pytest.mark.ros
def test_the_node_in_camera_mode_waits_out_the_minimum_period_on_a_timer(ros_domain: int) -> None:
    import time

    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from icl_policy_node.ros.policy_node import PolicyNode
    from ros_harness import capture_publishers, node_in_process

    with node_in_process(ros_domain, PolicyNode, "-p", "mode:=camera", "-p", "min_action_period:=0.3") as node:
        published = capture_publishers(node)
        node._on_plan(String(data=PLAN.to_json()))
        node._on_image(_frame(1))
        start = time.monotonic()
        node._on_image(_frame(2))
        assert len(published["/cmd_vel"]) == 1, "the second frame came within the period"
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        deadline = start + 5.0
        while len(published["/cmd_vel"]) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        assert len(published["/cmd_vel"]) == 2, "the held frame is acted on once the period has passed"
        assert time.monotonic() - start >= 0.29


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_a_best_effort_camera_drives_the_policy_node_in_camera_mode(ros_domain: int, ros_client) -> None:
    """A plain rclpy publisher with the sensor-data profile (best-effort, volatile), as a camera
    driver or ``ros2 bag play`` offers it; lock-step: each frame waits for the command it causes."""
    import time

    from geometry_msgs.msg import Twist
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from icl_common.core import topics
    from icl_common.ros.nodes import LATCHED_QOS
    from policy_fixtures import last_status, ros_args
    from ros_harness import NodeProcess, collect, wait_for_subscribers

    camera = ros_client.node.create_publisher(Image, topics.CAMERA_TOPIC, qos_profile_sensor_data)
    received = {"status": collect(ros_client, String, topics.POLICY_STATUS_TOPIC),
                "twists": collect(ros_client, Twist, topics.CMD_VEL_TOPIC, qos=10)}
    with NodeProcess("policy_node", ros_domain, ros_args(mode="camera", min_action_period=0.0, max_steps=5)) as policy:
        plans = ros_client.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS)
        wait_for_subscribers(ros_client, plans, timeout=60)
        ros_client.spin_until(lambda: last_status(received).get("checkpoint_loads") == 1, 60, "the checkpoint to load")
        plans.publish(String(data=PLAN.to_json()))
        ros_client.spin_until(lambda: last_status(received).get("stage_text") is not None, 10, "the plan")
        sent, deadline = 0, time.monotonic() + 30
        while sent < 5:  # best-effort: a frame sent before the policy matched is lost, so send again
            assert time.monotonic() < deadline, f"only {sent} of 5 frames were answered within 30 s"
            camera.publish(_frame(100 + sent, 20 * sent))
            try:
                ros_client.spin_until(lambda: len(received["twists"]) > sent, 1.0, f"the command for frame {sent}")
            except TimeoutError:
                continue
            sent += 1
        ros_client.spin_until(lambda: last_status(received).get("done"), 10, "the policy to stop")
        camera.publish(_frame(200))
        ros_client.spin_for(0.5)
        status = last_status(received)
        assert (status["step"], status["reason"], status["mode"], status["verified"]) == (5, "max_steps", "camera", False)
        assert len(received["twists"]) == 6 and received["twists"][-1].linear.x == received["twists"][-1].angular.z == 0
        assert "best_effort/volatile" in policy.log(), "the camera subscription followed the publisher"
        assert policy.alive()


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_camera_mode_on_the_sim_acts_once_per_answer_frame_at_the_minimum_period(ros_domain: int, ros_client) -> None:
    """The sim's latched frames without its documents: each action's answer frame is the next
    frame, acted on once ``min_action_period`` has passed (the pace timer), never twice."""
    import time

    from geometry_msgs.msg import Twist
    from std_msgs.msg import String

    from icl_common.core import topics
    from icl_common.ros.nodes import LATCHED_QOS
    from policy_fixtures import last_status, ros_args, states_of
    from ros_harness import NodeProcess, collect, wait_for_subscribers

    arrivals: list[float] = []
    received = {"status": collect(ros_client, String, topics.POLICY_STATUS_TOPIC),
                "states": collect(ros_client, String, topics.SIM_STATE_TOPIC)}
    ros_client.node.create_subscription(Twist, topics.CMD_VEL_TOPIC, lambda msg: arrivals.append(time.monotonic()), 10)
    with NodeProcess("sim_node", ros_domain), \
            NodeProcess("policy_node", ros_domain, ros_args(mode="camera", min_action_period=0.4, max_steps=4)):
        plans = ros_client.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS)
        wait_for_subscribers(ros_client, plans, count=2, timeout=60)
        plans.publish(String(data=PLAN.to_json()))
        ros_client.spin_until(lambda: last_status(received).get("done"), 60, "the policy to stop")
        ros_client.spin_until(lambda: len(arrivals) >= 5, 10, "the zero Twist of the stop")
        ros_client.spin_for(1.0)  # nothing more may come: the episode is over
    actions = [s for s in states_of(received["states"]) if s.event == "action"]
    assert last_status(received)["reason"] == "max_steps" and len(actions) == 4, "one primitive per decision"
    gaps = np.diff(arrivals[:4])
    assert len(arrivals) == 5 and (gaps >= 0.39).all(), gaps

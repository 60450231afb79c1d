"""An instruction sent the documented ways reaches the instruction node when another node (a
recorder) subscribes to ``/instruction`` too and is matched first: ``icl instruct`` waits for the
instruction node's own subscription, and ``ros2 topic pub --once -w 2 --keep-alive 2`` for both
(``-w``: the subscriber count; ``--keep-alive``: time for the reader's side of the match, which
can come after the writer's). Plain ``--once`` waits for one subscriber, which may be the
recorder's, and the instruction is lost: the first test shows it (beside a running graph and
recorder it answered 3 of 6 here, with ``-w 2 --keep-alive 2`` 6 of 6)."""
from __future__ import annotations

import os
import subprocess
import time

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from icl_common.core.processes import ros_environment, stop_process
from icl_common.ros.nodes import EVENT_QOS, LATCHED_QOS
from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import Plan
from ros_harness import VENV_BIN, NodeProcess, TestClient, collect

pytestmark = pytest.mark.ros

ROS2 = VENV_BIN / "ros2"
needs_ros2 = pytest.mark.skipif(not ROS2.exists(),
                                reason=f"{ROS2} is absent (make installs it from ../shared/ros2-tools)")
TEXT = "find the bread, take it"
#: What a recorder (``icl record``, ``ros2 bag record``) subscribes /instruction with: reliable, volatile.
RECORDER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


def spin_both(clients: list[TestClient], condition, timeout: float, what: str, check=lambda: None) -> None:
    """Spin every client until ``condition()``; TimeoutError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        check()
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        for client in clients:
            client.executor.spin_once(timeout_sec=0.02)


def plans_with_text(received: list, text: str) -> list[Plan]:
    return [plan for plan in (Plan.from_json(message.data) for message in received) if plan.text == text]


def ros2_topic_pub(domain: int, *flags: str) -> subprocess.Popen:
    env = {**ros_environment(domain), "PATH": f"{VENV_BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    command = [str(ROS2), "topic", "pub", *flags, "/instruction", "std_msgs/msg/String", f"data: '{TEXT}'"]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


@needs_ros2
def test_ros2_topic_pub_once_beside_a_recorder_needs_w_2_and_keep_alive(ros_domain: int) -> None:
    recorder, observer = TestClient(ros_domain, "recorder"), TestClient(ros_domain, "observer")
    try:
        recorded = collect(recorder, String, "/instruction", RECORDER_QOS)
        plans = collect(observer, String, "/instruction/stages", LATCHED_QOS)

        # --once waits for one subscriber, here the recorder's, publishes and is gone 0.1 s later
        once = ros2_topic_pub(ros_domain, "--once")
        try:
            spin_both([recorder], lambda: once.poll() is not None, 60, "ros2 topic pub --once to exit")
        finally:
            stop_process(once)
        assert "publishing #1" in once.stdout.read()
        with NodeProcess("instruction_node", ros_domain) as node:
            spin_both([recorder, observer], lambda: node.alive() and "config:" in node.log(), 30, "the node's start")
            with pytest.raises(TimeoutError):
                spin_both([recorder, observer], lambda: bool(plans_with_text(plans, TEXT)), 3, "a plan")
            # -w 2 waits for the recorder's and the instruction node's subscriptions; --keep-alive lets
            # the reliable writer repeat the sample until the node's side has matched it too
            delivered = ros2_topic_pub(ros_domain, "--once", "-w", "2", "--keep-alive", "2",
                                       "--max-wait-time-secs", "60")
            try:
                spin_both([recorder, observer], lambda: bool(plans_with_text(plans, TEXT)), 60, "the plan of the "
                          "instruction", check=lambda: None if node.alive() else pytest.fail(node.log()))
            finally:
                stop_process(delivered)
            assert plans_with_text(plans, TEXT)[0] == parse_instruction(TEXT)
            spin_both([recorder], lambda: TEXT in [m.data for m in recorded], 10, "the recorder's copy")
    finally:
        recorder.close()
        observer.close()


def test_icl_instruct_waits_for_the_instruction_node_s_own_subscription(ros_domain: int) -> None:
    """A stand-in instruction node whose reply topics are up before its /instruction subscription,
    beside a recorder already subscribed: ``icl instruct`` publishes only once the stand-in's
    subscription is matched, so the stand-in gets the instruction and answers it."""
    recorder, stand_in = TestClient(ros_domain, "recorder"), TestClient(ros_domain, "icl_instruction")
    instruct = None
    try:
        recorded = collect(recorder, String, "/instruction", RECORDER_QOS)
        plans = stand_in.node.create_publisher(String, "/instruction/stages", LATCHED_QOS)
        stand_in.node.create_publisher(String, "/instruction/error", LATCHED_QOS)
        instruct = subprocess.Popen([str(VENV_BIN / "icl"), "instruct", TEXT, "--timeout", "60"],
                                    env=ros_environment(ros_domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, start_new_session=True)
        # icl instruct is up once its writer matches the recorder; the stand-in is not subscribed yet
        spin_both([recorder, stand_in], lambda: bool(recorder.node.get_publishers_info_by_topic("/instruction")), 60,
                  "icl instruct's publisher")
        with pytest.raises(TimeoutError):
            spin_both([recorder, stand_in], lambda: bool(recorded), 2, "an instruction sent too early")

        received: list = []

        def answer(message: String) -> None:
            received.append(message.data)
            plans.publish(String(data=parse_instruction(message.data).to_json()))

        stand_in.node.create_subscription(String, "/instruction", answer, EVENT_QOS)
        spin_both([recorder, stand_in], lambda: instruct.poll() is not None, 60, "icl instruct to exit")
        out, err = instruct.communicate()
        assert instruct.returncode == 0, err
        assert received == [TEXT] and [m.data for m in recorded] == [TEXT]
        assert Plan.from_json(out) == parse_instruction(TEXT)
    finally:
        if instruct is not None:
            stop_process(instruct)
        recorder.close()
        stand_in.close()

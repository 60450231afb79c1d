"""Overload is explicit, never silent: bursts against the real nodes (multi-process, Fast DDS).

* Every call of a sim service is answered: up to ``service_queue_depth`` requests wait their
  turn and are carried out, each one beyond them is answered at once as busy (``success=false``,
  a message starting "busy" that names the service). A call that is not answered times out at
  the client (what every client in this project does) instead of waiting.
* The instruction node answers every instruction it takes and reports how many DDS lost: for a
  burst at full speed, answers + reported losses = instructions sent.
"""
from __future__ import annotations

import json
import time

import pytest

pytestmark = pytest.mark.ros

CALL_TIMEOUT_S = 60.0
#: The instruction the burst test sends until it is answered, before the burst.
PROBE = "find the mug"


def burst(client, service, make_request, count: int, timeout: float = CALL_TIMEOUT_S) -> tuple[int, int, float]:
    """Send ``count`` requests at once and spin until each is answered or, after ``timeout`` seconds,
    given up at the client; (answered, timed out, seconds until the last answer)."""
    futures = [service.call_async(make_request()) for _ in range(count)]
    start = time.monotonic()
    try:
        client.spin_until(lambda: all(future.done() for future in futures), timeout, f"{count} answers")
    except TimeoutError:
        pass
    seconds = time.monotonic() - start
    timed_out = [future for future in futures if not future.done()]
    for future in timed_out:
        service.remove_pending_request(future)
    answered = [future for future in futures if future.done() and future.result() is not None]
    assert len(answered) + len(timed_out) == count, "every call is answered or times out"
    return len(answered), len(timed_out), seconds


def answers(futures: list) -> tuple[int, list[str]]:
    """(calls carried out, messages of the busy answers) of answered ``futures``."""
    from icl_sim_node.ros.request_queue import BUSY

    results = [future.result() for future in futures if future.done() and future.result() is not None]
    busy = [result.message for result in results if not result.success and result.message.startswith(BUSY)]
    return len(results) - len(busy), busy


def flood(client, service, make_request, count: int, timeout: float = CALL_TIMEOUT_S) -> tuple[int, list[str], float]:
    """``count`` concurrent calls; (carried out, busy messages, seconds), asserting every call was
    answered within ``timeout``."""
    futures = [service.call_async(make_request()) for _ in range(count)]
    start = time.monotonic()
    client.spin_until(lambda: all(future.done() for future in futures), timeout, f"{count} answers on {service.srv_name}")
    done, busy = answers(futures)
    assert done + len(busy) == count
    return done, busy, time.monotonic() - start


def ready_clients(client, *services) -> None:
    """Wait for each service and for the answer to one call: then the server has matched this
    client's response reader too (an answer sent before that is lost: docs/ros.md, "Discovery race")."""
    for service in services:
        assert service.wait_for_service(timeout_sec=60.0), f"{service.srv_name} not available"
        request = service.srv_type.Request()
        client.spin_until(lambda: _answered(client, service, request), 30.0, f"a first answer on {service.srv_name}")


def _answered(client, service, request) -> bool:
    future = service.call_async(request)
    try:
        client.spin_until(future.done, 1.0, "an answer")
    except TimeoutError:
        service.remove_pending_request(future)
        return False
    return True


def test_service_bursts_beyond_the_queue_are_each_answered_busy(ros_domain: int, ros_client) -> None:
    from std_srvs.srv import SetBool, Trigger

    from icl_common.ros.nodes import SERVICE_QOS
    from ros_harness import NodeProcess

    gripper = ros_client.node.create_client(SetBool, "/gripper", qos_profile=SERVICE_QOS)
    reset = ros_client.node.create_client(Trigger, "/sim/reset", qos_profile=SERVICE_QOS)
    with NodeProcess("sim_node", ros_domain, ["--ros-args", "-p", "image_size:=32", "-p", "service_queue_depth:=50"]):
        ready_clients(ros_client, gripper, reset)
        for service, make_request in ((gripper, lambda: SetBool.Request(data=True)), (reset, Trigger.Request)):
            done, busy, seconds = flood(ros_client, service, make_request, 300)
            print(f"300 concurrent {service.srv_name} calls: {done} carried out, {len(busy)} busy, {seconds:.1f} s")
            assert done > 50 and busy, "the queue's 50 and what came while they were carried out; the rest busy"
            assert set(busy) == {f"busy: 50 requests are already waiting on {service.srv_name}; nothing was done, "
                                 "call again later"}


def test_a_flood_twice_the_default_queue_gets_every_answer(ros_domain: int, ros_client) -> None:
    from std_srvs.srv import SetBool

    from icl_common.ros.nodes import SERVICE_QOS
    from ros_harness import NodeProcess

    gripper = ros_client.node.create_client(SetBool, "/gripper", qos_profile=SERVICE_QOS)
    with NodeProcess("sim_node", ros_domain, ["--ros-args", "-p", "image_size:=32"]):
        ready_clients(ros_client, gripper)
        done, busy, seconds = flood(ros_client, gripper, lambda: SetBool.Request(data=True), 2000)
        print(f"2000 concurrent /gripper calls: {done} carried out, {len(busy)} busy, {seconds:.1f} s")
        assert done >= 1000


def test_a_call_nobody_answers_times_out_at_the_client(ros_client) -> None:
    from std_srvs.srv import SetBool

    nobody = ros_client.node.create_client(SetBool, "/gripper")
    assert burst(ros_client, nobody, SetBool.Request, 3, timeout=0.5)[:2] == (0, 3)


def test_an_instruction_burst_is_answered_or_reported_lost(ros_domain: int, ros_client) -> None:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from ros_harness import NodeProcess, wait_for_subscribers

    sent = 3000
    everything = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
    plans, errors = [], []
    ros_client.node.create_subscription(String, "/instruction/stages", plans.append, everything)
    ros_client.node.create_subscription(String, "/instruction/error", errors.append, everything)
    instructions = ros_client.node.create_publisher(String, "/instruction", 10)  # a plain sender's default queue

    def answers_and_losses() -> tuple[int, int]:
        reports = [json.loads(message.data) for message in errors]
        lost = max([report.get("dropped", 0) for report in reports], default=0)
        burst_plans = sum(1 for message in plans if json.loads(message.data)["text"] != PROBE)
        return burst_plans + sum(1 for report in reports if report["text"] is not None), lost

    with NodeProcess("instruction_node", ros_domain):
        wait_for_subscribers(ros_client, instructions)
        sync_with_instruction_node(ros_client, instructions, plans)
        for i in range(sent):
            instructions.publish(String(data="find the bread, take it" if i % 2 else f"find the {i}"))
        ros_client.spin_until(lambda: sum(answers_and_losses()) >= sent, 120, f"answers or losses for {sent}")
        answered, lost = answers_and_losses()
        print(f"{sent} instructions at full speed: {answered} answered, {lost} reported lost")
        assert answered + lost == sent


def sync_with_instruction_node(client, instructions, plans: list, timeout: float = 30.0) -> None:
    """Return once the instruction node has answered a probe sent on ``instructions``: its reader
    has then matched this writer, so nothing more is dropped unreported (a volatile reader drops,
    without a word, what a writer sent before the reader matched it: docs/ros.md, "Discovery race")."""
    from std_msgs.msg import String

    deadline = time.monotonic() + timeout
    while not any(json.loads(message.data)["text"] == PROBE for message in plans):
        if time.monotonic() > deadline:
            raise TimeoutError(f"the instruction node did not answer a probe within {timeout:.0f} s")
        instructions.publish(String(data=PROBE))
        try:
            client.spin_until(lambda: any(json.loads(m.data)["text"] == PROBE for m in plans), 1.0, "the probe's plan")
        except TimeoutError:
            continue

"""QoS that works with the ecosystem (docs/ros.md, "QoS"): what the graph offers matches every common
subscriber, and the camera subscription (``camera_qos``) takes a latched sim, a reliable publisher
and a best-effort camera driver or ``ros2 bag play`` alike (:class:`MatchingSubscription`)."""
from __future__ import annotations

import time

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from icl_common.ros.nodes import LATCHED_QOS, SENSOR_QOS, SUBSCRIPTION_QOS_CHOICES, matching_qos
from icl_policy_node.core.policy_config import CAMERA_QOS_CHOICES

BEST_EFFORT, RELIABLE = ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE
VOLATILE, TRANSIENT = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL
RELIABLE_VOLATILE = QoSProfile(depth=10, reliability=RELIABLE, durability=VOLATILE)


@pytest.mark.parametrize(("offered", "reliability", "durability"), [
    ([], RELIABLE, TRANSIENT),
    ([LATCHED_QOS], RELIABLE, TRANSIENT),
    ([RELIABLE_VOLATILE], RELIABLE, VOLATILE),
    ([qos_profile_sensor_data], BEST_EFFORT, VOLATILE),
    ([LATCHED_QOS, qos_profile_sensor_data], BEST_EFFORT, VOLATILE),
    ([LATCHED_QOS, RELIABLE_VOLATILE], RELIABLE, VOLATILE),
])
def test_the_matching_qos_is_the_strongest_every_publisher_matches(offered, reliability, durability) -> None:
    qos = matching_qos(offered, depth=7)
    assert (qos.reliability, qos.durability, qos.depth) == (reliability, durability, 7)


def test_the_sensor_profile_is_rclpys_and_the_choices_are_one_list() -> None:
    assert (SENSOR_QOS.reliability, SENSOR_QOS.durability, SENSOR_QOS.depth) == (
        qos_profile_sensor_data.reliability, qos_profile_sensor_data.durability, qos_profile_sensor_data.depth)
    assert tuple(SUBSCRIPTION_QOS_CHOICES) == CAMERA_QOS_CHOICES


@pytest.fixture
def publisher_node(ros_domain: int):
    """A second participant on the test's domain, for the publishers."""
    from ros_harness import TestClient

    node = TestClient(ros_domain, "publishers")
    try:
        yield node
    finally:
        node.close()


def _spin_both(client, other, condition, timeout: float, what: str) -> float:
    """Spin both nodes until ``condition()``; the seconds it took."""
    start = time.monotonic()
    while not condition():
        assert time.monotonic() - start < timeout, f"timed out after {timeout:.0f} s waiting for {what}"
        client.executor.spin_once(timeout_sec=0.02)
        other.executor.spin_once(timeout_sec=0.0)
    return time.monotonic() - start


@pytest.mark.ros
def test_a_latched_publisher_matches_every_common_subscriber(ros_client, publisher_node) -> None:
    from std_msgs.msg import String

    publisher = publisher_node.node.create_publisher(String, "qos_probe", LATCHED_QOS)
    for qos in (qos_profile_sensor_data, RELIABLE_VOLATILE, LATCHED_QOS, 10):
        ros_client.node.create_subscription(String, "qos_probe", lambda msg: None, qos)
    _spin_both(ros_client, publisher_node, lambda: publisher.get_subscription_count() == 4, 20, "4 matched readers")


@pytest.mark.ros
def test_auto_follows_the_publishers_latched_best_effort_and_latched_again(ros_client, publisher_node) -> None:
    from std_msgs.msg import String

    from icl_common.ros.nodes import MatchingSubscription

    latched = publisher_node.node.create_publisher(String, "qos_probe", LATCHED_QOS)
    latched.publish(String(data="latched 1"))
    received: list[str] = []
    camera = MatchingSubscription(ros_client.node, String, "qos_probe", lambda msg: received.append(msg.data), 10,
                                  recheck_period=0.2)
    _spin_both(ros_client, publisher_node, lambda: "latched 1" in received, 20, "the latched sample")
    assert camera.qos.durability == TRANSIENT, "a subscriber that starts later gets the latched sample"

    sensor = publisher_node.node.create_publisher(String, "qos_probe", qos_profile_sensor_data)
    seconds = _spin_both(ros_client, publisher_node, lambda: camera.qos.reliability == BEST_EFFORT, 20,
                         "the subscription to follow the best-effort publisher")
    print(f"switched to best-effort {seconds:.2f} s after the best-effort publisher appeared")

    def sent_and_received(publisher, text: str) -> bool:
        publisher.publish(String(data=text))  # again until it arrives: best-effort drops before matching
        ros_client.executor.spin_once(timeout_sec=0.05)
        return text in received

    _spin_both(ros_client, publisher_node, lambda: sent_and_received(sensor, "best effort"), 20, "the camera's sample")
    _spin_both(ros_client, publisher_node, lambda: sent_and_received(latched, "latched 2"), 20, "the sim's sample")

    publisher_node.node.destroy_publisher(sensor)
    before = received.count("latched 2")
    _spin_both(ros_client, publisher_node, lambda: camera.qos.durability == TRANSIENT, 20, "latched again")
    _spin_both(ros_client, publisher_node, lambda: received.count("latched 2") > before, 20,
               "the latched sample again, for the new subscription")
    assert camera.changes == 2


@pytest.mark.ros
@pytest.mark.parametrize(("choice", "matches_best_effort", "gets_the_latched_sample"), [
    ("sensor_data", True, False), ("reliable", False, False), ("latched", False, True)])
def test_a_fixed_choice_keeps_its_qos(ros_client, publisher_node, choice: str, matches_best_effort: bool,
                                      gets_the_latched_sample: bool) -> None:
    from std_msgs.msg import String

    from icl_common.ros.nodes import MatchingSubscription

    sensor = publisher_node.node.create_publisher(String, "qos_probe", qos_profile_sensor_data)
    latched = publisher_node.node.create_publisher(String, "qos_probe", LATCHED_QOS)
    latched.publish(String(data="sent before the subscription"))
    received: list[str] = []
    camera = MatchingSubscription(ros_client.node, String, "qos_probe", lambda msg: received.append(msg.data), 5,
                                  choice)
    _spin_both(ros_client, publisher_node, lambda: latched.get_subscription_count() == 1, 20, "the latched publisher")
    if matches_best_effort:
        _spin_both(ros_client, publisher_node, lambda: sensor.get_subscription_count() == 1, 20, "the camera")
    deadline = time.monotonic() + 1.0  # time enough for a match and a latched sample (the latched choice gets it)
    _spin_both(ros_client, publisher_node, lambda: time.monotonic() > deadline, 5, "a second")
    assert sensor.get_subscription_count() == int(matches_best_effort), "only best-effort matches a best-effort camera"
    assert received == (["sent before the subscription"] if gets_the_latched_sample else []), \
        "only a transient-local subscription gets what a latched publisher sent before it matched"
    assert camera.changes == 0 and not camera.adaptive


@pytest.mark.ros
def test_an_unknown_choice_is_refused_by_name(ros_client) -> None:
    from std_msgs.msg import String

    from icl_common.ros.nodes import MatchingSubscription

    with pytest.raises(ValueError, match="QoS 'fast' for camera is not supported; choose one of auto, sensor_data"):
        MatchingSubscription(ros_client.node, String, "camera", lambda msg: None, 5, "fast")


def test_the_trainers_camera_qos_is_checked_by_its_config() -> None:
    from icl_policy_node.ros.ros_backend import RosBackendConfig

    assert RosBackendConfig().camera_qos == "auto"
    with pytest.raises(ValueError, match="camera_qos 'fast' is not supported; choose one of auto, sensor_data"):
        RosBackendConfig(camera_qos="fast")

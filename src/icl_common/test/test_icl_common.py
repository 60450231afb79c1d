"""Smoke test of the installed icl_common (``colcon test``; the full suite is ``make test``)."""
from rclpy.validate_topic_name import validate_topic_name

from icl_common.core import topics
from icl_common.core.processes import ros_environment


def test_default_names_are_relative_ros_names() -> None:
    for name in (*topics.DESIGN_TOPICS, topics.GRIPPER_SERVICE, topics.SIM_RESET_SERVICE):
        validate_topic_name(name)
        assert not name.startswith("/"), f"{name} would not move with a namespace"


def test_node_environment_names_its_domain() -> None:
    environment = ros_environment(7, base={})
    assert environment["ROS_DOMAIN_ID"] == "7" and environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"

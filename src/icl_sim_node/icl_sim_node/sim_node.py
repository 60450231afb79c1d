"""The ``icl_sim`` node (``ros2 run icl_sim_node sim_node``, ``icl sim``): the kitchen world on ROS.

Publishes ``/camera/image_raw`` (rgb8), ``/odom`` and ``/sim/state`` (JSON, see
:mod:`icl_sim_node.sim_session`) once at start, after every primitive and after every reset
(a plan only gives a ``/sim/state`` document); they are latched (transient-local, depth 1), so a node that starts later still gets the current
frame. Subscribes ``/cmd_vel`` (discrete mode: one Twist = one primitive; continuous mode:
velocity integrated at ``control_rate_hz``) and ``/instruction/stages`` (the plan whose task
events ``/sim/state`` reports). Serves ``/gripper`` (SetBool: true picks up, false places) and
``/sim/reset`` (Trigger). Bad input is logged (throttled) and ignored; it never stops the node.
"""
from __future__ import annotations

import json
import sys
import time
from typing import Any, Sequence

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from icl_instruction_node.ros_common import COMMAND_QOS, LATCHED_QOS, declare_config, run_node
from icl_sim_node.sim_bridge import SimNodeConfig, TwistIntegrator, check_twist, discrete_primitive, planar_pose, yaw_quaternion
from icl_sim_node.sim_session import WHOLE_PLAN, SimSession
from icl_sim_node.world import KitchenWorld, WorldConfig

CAMERA_FRAME, ODOM_FRAME, BASE_FRAME = "camera", "odom", "base_link"
#: Seconds between two log lines of the same kind of bad input.
LOG_THROTTLE_S = 1.0


class SimNode(Node):
    """Turns ROS messages into :class:`SimSession` calls and publishes what comes back."""

    def __init__(self) -> None:
        super().__init__("icl_sim")
        self.config = declare_config(self, SimNodeConfig)
        world = KitchenWorld(WorldConfig(layout=self.config.layout, image_size=self.config.image_size, seed=self.config.seed))
        self.session = SimSession(world, self.config.reward_config())
        self._seed_in_use = self.config.seed
        self._image_pub = self.create_publisher(Image, self.config.camera_topic, LATCHED_QOS)
        self._odom_pub = self.create_publisher(Odometry, self.config.odom_topic, LATCHED_QOS)
        self._state_pub = self.create_publisher(String, self.config.state_topic, LATCHED_QOS)
        self.create_subscription(Twist, self.config.cmd_vel_topic, self._on_cmd_vel, COMMAND_QOS)
        self.create_subscription(String, self.config.stages_topic, self._on_plan, LATCHED_QOS)
        self.create_service(SetBool, self.config.gripper_service, self._on_gripper)
        self.create_service(Trigger, self.config.reset_service, self._on_reset)
        self._integrator = TwistIntegrator(command_timeout_s=self.config.command_timeout_s)
        if self.config.motion_mode == "continuous":
            self._last_tick = time.monotonic()
            self.create_timer(1.0 / self.config.control_rate_hz, self._on_control_tick)
        self._publish(self.session.reset(seed=self.config.seed, stage=self.config.task_stage))

    # --- inputs --------------------------------------------------------------------------
    def _on_cmd_vel(self, msg: Twist) -> None:
        linear = (msg.linear.x, msg.linear.y, msg.linear.z)
        angular = (msg.angular.x, msg.angular.y, msg.angular.z)
        check = check_twist(linear, angular, self.config)
        if check.rejected:
            self.get_logger().warning(check.rejected, throttle_duration_sec=LOG_THROTTLE_S)
            return
        if check.clamped:
            self.get_logger().warning(
                f"Twist clamped to linear.x={check.linear_x}, angular.z={check.angular_z} "
                f"(limits {self.config.max_linear_speed} m/s, {self.config.max_angular_speed} rad/s)",
                throttle_duration_sec=LOG_THROTTLE_S,
            )
        if self.config.motion_mode == "continuous":
            self._integrator.command(check.linear_x, check.angular_z, time.monotonic())
            return
        action = discrete_primitive(check.linear_x, check.angular_z)
        if action is not None:
            self._act(action)

    def _on_control_tick(self) -> None:
        now = time.monotonic()
        for action in self._integrator.advance(now - self._last_tick, now):
            self._act(action)
        self._last_tick = now

    def _on_plan(self, msg: String) -> None:
        document = self.session.set_plan(msg.data)
        if document["error"]:
            self.get_logger().error(f"plan on {self.config.stages_topic} rejected: {document['error']}",
                                    throttle_duration_sec=LOG_THROTTLE_S)
        else:
            self.get_logger().info(f"task: {document['task']['plan']!r}")
        self._state_pub.publish(String(data=json.dumps(document)))  # no new frame: nothing moved

    def _on_gripper(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.success, response.message, document = self.session.gripper(bool(request.data))
        self._publish(document)
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        seed = self.get_parameter("seed").value
        stage = self.get_parameter("task_stage").value
        if stage < WHOLE_PLAN:  # parameters keep their declared int type; the range is ours to check
            response.success = False
            response.message = f"bad parameter task_stage={stage!r}; allowed: -1 (whole plan) or a stage index >= 0"
            return response
        new_seed = seed if seed != self._seed_in_use else None  # same seed: the episode sequence goes on
        self._seed_in_use = seed
        document = self.session.reset(seed=new_seed, stage=stage)
        self._publish(document)
        pose = document["ground_truth"]["pose"]
        response.success = True
        response.message = f"episode {document['episode']} started at {pose}" + (
            f"; task error: {document['error']}" if document["error"] else ""
        )
        return response

    # --- outputs -------------------------------------------------------------------------
    def _act(self, action: int) -> None:
        _, document = self.session.act(action)
        self._publish(document)

    def _publish(self, document: dict[str, Any]) -> None:
        stamp = self.get_clock().now().to_msg()
        image = self.session.world.render()
        frame = Image()
        frame.header.stamp = stamp
        frame.header.frame_id = CAMERA_FRAME
        frame.height, frame.width = int(image.shape[0]), int(image.shape[1])
        frame.encoding = "rgb8"
        frame.step = frame.width * 3
        frame.data = image.tobytes()
        self._image_pub.publish(frame)
        self._odom_pub.publish(self._odometry(document["ground_truth"]["pose"], stamp))
        self._state_pub.publish(String(data=json.dumps(document)))

    @staticmethod
    def _odometry(pose: dict[str, int], stamp: Any) -> Odometry:
        x, y, yaw = planar_pose(pose["x"], pose["y"], pose["heading"])
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = ODOM_FRAME
        odom.child_frame_id = BASE_FRAME
        odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
        q = odom.pose.pose.orientation
        q.x, q.y, q.z, q.w = yaw_quaternion(yaw)
        return odom

    def on_shutdown(self) -> None:
        """Release the PyBullet client."""
        self.session.world.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sim node until SIGINT/SIGTERM; a bad parameter exits with status 2 and says which."""
    return run_node(SimNode, "sim_node", argv)


if __name__ == "__main__":
    sys.exit(main())

"""The ``icl_sim`` node (``ros2 run icl_sim_node sim_node``, ``icl sim``): the kitchen world on ROS.

Publishes ``/camera/image_raw`` (rgb8, frame ``camera_optical_frame``), its ``/camera/camera_info``
(the render's intrinsics, :mod:`icl_sim_node.core.camera_model`), ``/odom`` and ``/sim/state``
(JSON, see :mod:`icl_sim_node.core.sim_session`) once at start, after every primitive and after every reset
(a plan only gives a ``/sim/state`` document); they are latched (transient-local, depth 1), so a node that starts later still gets the current
frame. Subscribes ``/cmd_vel`` (discrete mode: one Twist = one primitive; continuous mode:
velocity integrated at ``control_rate_hz``) and ``/instruction/stages`` (the plan whose task
events ``/sim/state`` reports). Serves ``/gripper`` (SetBool: true picks up, false places), Table
I's interactions ``/open`` and ``/toggle`` (SetBool: true opens / switches on, false closes /
switches off), ``/fill``, ``/pour`` and ``/wash`` (Trigger), each one step of the episode
(:meth:`SimSession.interact`, docs/ros.md "Interaction services"), and ``/sim/reset`` (Trigger),
each a :class:`~icl_sim_node.ros.request_queue.QueuedService`: up to ``service_queue_depth``
requests wait their turn, and one beyond them is answered at once with ``success=false`` and a
message starting "busy", so every call gets an answer. Bad input is logged (throttled, clipped)
and ignored; it never stops the node. One warning at start says when other hosts can reach the
domain (docs/security.md).
"""
from __future__ import annotations

import sys
import time
from functools import partial
from typing import Any, Sequence

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from icl_common.core import topics
from icl_common.core.log_text import clip
from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS, declare_config, run_node, warn_if_domain_open
from icl_sim_node.core.camera_model import (BASE_FRAME, CAMERA_OPTICAL_FRAME, DISTORTION_MODEL, ODOM_FRAME,
                                            camera_info_topic, intrinsics)
from icl_sim_node.core.sim_config import SimNodeConfig
from icl_sim_node.core.sim_session import SERVICE_ACTIONS, SimSession, takes_bool
from icl_sim_node.core.sim_state import SimState
from icl_sim_node.core.twist_motion import TwistIntegrator, check_twist, discrete_primitive, planar_pose, yaw_quaternion
from icl_sim_node.core.world import KitchenWorld, WorldConfig
from icl_sim_node.ros.request_queue import QueuedService

#: Seconds between two log lines of the same kind of bad input.
LOG_THROTTLE_S = 1.0


class SimNode(Node):
    """Turns ROS messages into :class:`SimSession` calls and publishes what comes back."""

    def __init__(self, context: Context | None = None) -> None:
        super().__init__("icl_sim", context=context)
        warn_if_domain_open(self)
        self.config = declare_config(self, SimNodeConfig, on_change=self._on_config)
        self.add_on_set_parameters_callback(self._check_task_stage)
        world = KitchenWorld(WorldConfig(layout=self.config.layout, image_size=self.config.image_size, seed=self.config.seed))
        self.session = SimSession(world, self.config.reward, self.config.start_set, self.config.seed)
        self._last_stamp_ns = 0
        self._seed_in_use = self.config.seed
        self._image_pub = self.create_publisher(Image, self.config.camera_topic, LATCHED_QOS)
        self._info_pub = self.create_publisher(CameraInfo, camera_info_topic(self.config.camera_topic), LATCHED_QOS)
        self._camera_info = self._camera_info_message(self.config.image_size)
        self._odom_pub = self.create_publisher(Odometry, self.config.odom_topic, LATCHED_QOS)
        self._state_pub = self.create_publisher(String, self.config.state_topic, LATCHED_QOS)
        self.create_subscription(Twist, self.config.cmd_vel_topic, self._on_cmd_vel, COMMAND_QOS)
        self.create_subscription(String, self.config.stages_topic, self._on_plan, LATCHED_QOS)
        depth = self.config.service_queue_depth
        self.services_queued = [QueuedService(self, service_type, name, partial(self._on_interaction, service), depth)
                                for service, (name, service_type) in interaction_services(self.config.gripper_service).items()]
        self.services_queued.append(QueuedService(self, Trigger, self.config.reset_service, self._on_reset, depth))
        self._integrator = TwistIntegrator(command_timeout_s=self.config.command_timeout_s)
        if self.config.motion_mode == "continuous":
            self._last_tick = time.monotonic()
            self.create_timer(1.0 / self.config.control_rate_hz, self._on_control_tick)
        stamp = self._next_stamp()
        self._publish(self.session.reset(stage=self.config.task_stage, stamp=stamp), stamp)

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
        stamp = self._next_stamp()
        document = self.session.set_plan(msg.data, stamp)
        if document.error:
            stages = self.resolve_topic_name(self.config.stages_topic)
            self.get_logger().error(f"plan on {stages} rejected: {clip(document.error)}",
                                    throttle_duration_sec=LOG_THROTTLE_S)
        elif document.task is not None:
            self.get_logger().info(f"task: '{clip(document.task.plan.model_text)}'")
        if document.has_frame:  # the plan restarted an episode that had not moved yet
            self._publish(document, stamp)
        else:
            self._state_pub.publish(String(data=document.to_json()))

    def _on_interaction(self, service: str, request: Any, response: Any) -> Any:
        """A call of interaction service ``service`` (a SetBool's or a Trigger's request/response)."""
        stamp = self._next_stamp()
        data = bool(request.data) if takes_bool(service) else True
        response.success, response.message, document = self.session.interact(service, data, stamp)
        self._publish(document, stamp)
        return response

    def _on_config(self, config: SimNodeConfig) -> None:
        """A live parameter change (``declare_config`` validated it): ``seed`` and ``task_stage`` are
        read at the next reset, ``start_set`` and ``reward`` at the next reset or plan, the speed
        limits at the next Twist."""
        self.config = config
        self.session.start_set, self.session.reward = config.start_set, config.reward

    def _check_task_stage(self, changed: list[Parameter]) -> SetParametersResult:
        """Refuse a ``task_stage`` beyond the plan in force, with the reason (the range refuses one
        beyond every plan; a later, shorter plan is refused with a logged ``plan_error``)."""
        session = getattr(self, "session", None)  # None while the node is being built
        for parameter in changed:
            if parameter.name == "task_stage" and isinstance(parameter.value, int) and session is not None:
                problem = session.stage_problem(parameter.value)
                if problem is not None:
                    return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        seed, stage = self.config.seed, self.config.task_stage
        new_seed = seed if seed != self._seed_in_use else None  # same seed: the episode sequence goes on
        self._seed_in_use = seed
        stamp = self._next_stamp()
        document = self.session.reset(seed=new_seed, stage=stage, stamp=stamp)
        if document.error:
            self.get_logger().error(f"{self.resolve_service_name(self.config.reset_service)}: episode "
                                    f"{document.episode} has no task: {clip(document.error)}",
                                    throttle_duration_sec=LOG_THROTTLE_S)
        self._publish(document, stamp)
        response.success = True
        response.message = f"episode {document.episode} started at {document.ground_truth['pose']}" + (
            f"; task error: {document.error}" if document.error else ""
        )
        return response

    # --- outputs -------------------------------------------------------------------------
    def _act(self, action: int) -> None:
        stamp = self._next_stamp()
        _, document = self.session.act(action, stamp)
        self._publish(document, stamp)

    def _next_stamp(self) -> tuple[int, int]:
        """A header stamp from the node's clock, later than every one before (frames pair by stamp)."""
        self._last_stamp_ns = max(self.get_clock().now().nanoseconds, self._last_stamp_ns + 1)
        return divmod(self._last_stamp_ns, 1_000_000_000)

    def _publish(self, document: SimState, stamp: tuple[int, int]) -> None:
        """The frame of ``document``'s state (stamped ``stamp``), the odometry, the document, then the
        frame's camera info (last: the policy waits for the document, not for the info)."""
        image = self.session.world.render()
        frame = Image()
        frame.header.stamp.sec, frame.header.stamp.nanosec = stamp
        frame.header.frame_id = CAMERA_OPTICAL_FRAME
        frame.height, frame.width = int(image.shape[0]), int(image.shape[1])
        frame.encoding = "rgb8"
        frame.step = frame.width * 3
        frame.data = image.tobytes()
        self._image_pub.publish(frame)
        self._odom_pub.publish(self._odometry(document.ground_truth["pose"], frame.header.stamp))
        self._state_pub.publish(String(data=document.to_json()))
        self._camera_info.header.stamp = frame.header.stamp
        self._info_pub.publish(self._camera_info)

    @staticmethod
    def _camera_info_message(size: int) -> CameraInfo:
        """The render's camera model (the header stamp is set per frame)."""
        camera = intrinsics(size)
        info = CameraInfo(width=camera.width, height=camera.height, distortion_model=DISTORTION_MODEL,
                          d=[0.0] * 5, k=camera.k, r=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), p=camera.p)
        info.header.frame_id = CAMERA_OPTICAL_FRAME
        return info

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


def interaction_services(gripper_service: str) -> dict[str, tuple[str, type]]:
    """Each interaction service's default name (:data:`SERVICE_ACTIONS`) -> the name it is served at
    (the gripper's is the ``gripper_service`` parameter) and its type (SetBool or Trigger); the
    sim serves them, the policy node and the ROS trainer call them."""
    return {service: (gripper_service if service == topics.GRIPPER_SERVICE else service,
                      SetBool if takes_bool(service) else Trigger) for service in SERVICE_ACTIONS}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sim node until SIGINT/SIGTERM; a bad parameter exits with status 2 and says which."""
    return run_node(SimNode, "sim_node", argv)


if __name__ == "__main__":
    sys.exit(main())

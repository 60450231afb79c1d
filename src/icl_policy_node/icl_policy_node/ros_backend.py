"""The ``ros`` environment backend of the trainer: one running sim node, driven over ROS.

It implements :class:`icl_policy_node.trainer.EnvBackend` with ``n_envs = 1``:

* ``reset(env, plan, seed)`` publishes the episode's plan on ``task_topic`` (latched; start the
  sim with ``-p stages_topic:=<task_topic>``), waits until the sim's ``/sim/state`` has taken it,
  calls ``/sim/reset`` and returns the features of the frame that answers. The start pose comes
  from the sim's own generator (its ``seed`` parameter), so ``seed`` is not used.
* ``step(env, action)`` publishes the Twist of a motion or calls ``/gripper``, waits for the
  ``"action"`` document and the frame that answer it, and computes the reward from the task
  events of that document with the run's :class:`RewardConfig`.

The sim answers every action and reset with exactly one frame and one state document (it
publishes the frame first; a plan gets a document only), and the trainer sends one request at
a time, so an answer is "one more document (and frame) than before the request". If no answer
comes within ``answer_timeout`` (the sim died or stalls), the backend logs it, waits for the sim to come back, resets it and goes on
from the new start state (the interrupted step is reported in ``info["interrupted"]``); a
restarted sim is recognised by its step counter going back. Callbacks run in the node's
executor; the backend's methods run in the training thread and wait on a condition variable.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from geometry_msgs.msg import Twist
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from icl_instruction_node import topics
from icl_instruction_node.plan import Plan
from icl_instruction_node.ros_common import COMMAND_QOS, LATCHED_QOS
from icl_sim_node.tasks import RewardConfig

from icl_policy_node.encoders import FrozenEncoder
from icl_policy_node.ros_conversions import FrameError, command_for_action, image_from_fields
from icl_policy_node.trainer import StepResult


class BackendStopped(RuntimeError):
    """The node is shutting down; the training thread must stop."""


@dataclass(frozen=True)
class RosBackendConfig:
    """Topics, services and timeouts of the ROS backend."""

    task_topic: str = "/training/task"
    image_topic: str = topics.CAMERA_TOPIC
    state_topic: str = topics.SIM_STATE_TOPIC
    cmd_vel_topic: str = topics.CMD_VEL_TOPIC
    gripper_service: str = topics.GRIPPER_SERVICE
    reset_service: str = topics.SIM_RESET_SERVICE
    answer_timeout: float = 10.0  # seconds for the sim to answer one request
    retry_period: float = 2.0  # seconds between looks for a sim that went away


@dataclass
class _Inbox:
    """What the callbacks received: counts, the newest document and frame."""

    documents: int = 0
    frames: int = 0
    document: dict[str, Any] | None = None
    frame: np.ndarray | None = None
    frame_stamp: tuple[int, int] = (0, 0)


class RosBackend:
    """:class:`~icl_policy_node.trainer.EnvBackend` on a sim node (see the module docstring)."""

    n_envs = 1

    def __init__(self, node: Node, config: RosBackendConfig, stop: threading.Event) -> None:
        """Make the publishers, clients and subscriptions on ``node`` (call from the node's thread)."""
        self.node = node
        self.config = config
        self.stop = stop
        self.encoder: FrozenEncoder | None = None
        self.feature_dim = 0
        self.reward = RewardConfig()
        self.image_size: int | None = None
        self.interruptions = 0
        self._inbox = _Inbox()
        self._changed = threading.Condition()
        self._plan: Plan | None = None  # the plan of the running episode
        self._last_step = 0
        self._task_pub = node.create_publisher(String, config.task_topic, LATCHED_QOS)
        self._cmd_pub = node.create_publisher(Twist, config.cmd_vel_topic, COMMAND_QOS)
        self._gripper = node.create_client(SetBool, config.gripper_service)
        self._reset = node.create_client(Trigger, config.reset_service)
        node.create_subscription(String, config.state_topic, self._on_state, LATCHED_QOS)
        node.create_subscription(Image, config.image_topic, self._on_image, LATCHED_QOS)

    def use(self, encoder: FrozenEncoder, reward: RewardConfig, image_size: int) -> "RosBackend":
        """Set the run's frozen encoder, reward and camera size (what a backend factory does)."""
        self.encoder, self.feature_dim, self.reward, self.image_size = encoder, encoder.feature_dim, reward, image_size
        return self

    # --- executor thread -------------------------------------------------------------------
    def _on_state(self, msg: String) -> None:
        try:
            document = json.loads(msg.data)
            int(document["step"]), str(document["event"])
        except (ValueError, KeyError, TypeError) as error:
            self.node.get_logger().error(f"ignoring {self.config.state_topic}: {error!r}", throttle_duration_sec=2.0)
            return
        with self._changed:
            if self._inbox.document is not None and document["step"] == self._inbox.document["step"]:
                return  # the same document delivered again
            self._inbox.documents += 1
            self._inbox.document = document
            self._changed.notify_all()

    def _on_image(self, msg: Image) -> None:
        try:
            image = image_from_fields(msg.encoding, msg.height, msg.width, msg.step, msg.data, self.image_size)
        except FrameError as error:
            self.node.get_logger().warning(f"skipped frame: {error}", throttle_duration_sec=2.0)
            return
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        with self._changed:
            if stamp == self._inbox.frame_stamp and stamp != (0, 0):
                return  # the same frame delivered again
            self._inbox.frames += 1
            self._inbox.frame, self._inbox.frame_stamp = image, stamp
            self._changed.notify_all()

    # --- training thread -------------------------------------------------------------------
    def _wait(self, condition: Callable[[_Inbox], bool], timeout: float) -> bool:
        """Wait until ``condition(inbox)`` holds (True) or ``timeout`` passes (False)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not condition(self._inbox):
                if self.stop.is_set():
                    raise BackendStopped("stop requested")
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.2))
        return True

    def _answer(self, request: Callable[[], bool], events: tuple[str, ...], with_frame: bool = True
                ) -> dict[str, Any] | None:
        """Send ``request()`` (False: it could not be sent) and wait for one more document of
        ``events`` (or ``"reset"``: a restarted sim) and, ``with_frame``, one more frame; the
        document or None."""
        with self._changed:
            documents, frames = self._inbox.documents, self._inbox.frames - (0 if with_frame else 1)

        def answered(inbox: _Inbox) -> bool:
            return (inbox.documents > documents and inbox.frames > frames and inbox.document is not None
                    and inbox.document["event"] in (*events, "reset"))

        if not request() or not self._wait(answered, self.config.answer_timeout):
            return None
        with self._changed:
            return self._inbox.document

    def _call(self, client: Any, request: Any) -> bool:
        """Call a service and wait for its response; False when it is not there or does not answer."""
        if not client.wait_for_service(timeout_sec=self.config.answer_timeout):
            return False
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        deadline = time.monotonic() + self.config.answer_timeout
        while not done.wait(0.2):
            if self.stop.is_set():
                raise BackendStopped("stop requested")
            if time.monotonic() > deadline:
                client.remove_pending_request(future)
                return False
        return future.result() is not None

    def _observation(self, document: dict[str, Any]) -> np.ndarray:
        """Frozen features of the frame that came with ``document``."""
        with self._changed:
            frame = self._inbox.frame
        assert frame is not None and self.encoder is not None
        self._last_step = int(document["step"])
        return self.encoder.encode(frame[None])[0]

    def _publish_plan(self, plan: Plan) -> bool:
        self._task_pub.publish(String(data=plan.to_json()))
        return True

    def _start_episode(self, plan: Plan) -> tuple[np.ndarray, dict[str, Any]]:
        """Give the sim ``plan`` (when it is not its task yet) and reset it, retrying until it answers."""
        while True:
            with self._changed:
                task = (self._inbox.document or {}).get("task") or {}
            taken = task.get("plan") == plan.text or self._answer(lambda: self._publish_plan(plan), ("plan",),
                                                                  with_frame=False)  # nothing moves
            if taken:
                document = self._answer(lambda: self._call(self._reset, Trigger.Request()), ("reset",))
                if document is not None and ((document.get("task") or {}).get("plan") == plan.text):
                    return self._observation(document), document
            self.node.get_logger().warning(
                f"the sim did not take the plan {plan.text!r} on {self.config.task_topic} or did not answer "
                f"{self.config.reset_service} (is it running, with stages_topic:={self.config.task_topic}?); "
                f"retrying in {self.config.retry_period:.0f} s")
            if self.stop.wait(self.config.retry_period):
                raise BackendStopped("stop requested")

    def reset(self, env: int, plan: Plan, seed: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Start ``plan`` on the sim (``env`` must be 0; the start pose is the sim's business)."""
        if env != 0:
            raise ValueError(f"the ros backend has one environment (0), got env {env}")
        self._plan = plan
        self._wait(lambda inbox: inbox.documents > 0 and inbox.frames > 0, self.config.answer_timeout)
        features, document = self._start_episode(plan)
        return features, {"start_pose": document["ground_truth"]["pose"], "state_key": document.get("state_key")}

    def _send(self, action: int) -> bool:
        command = command_for_action(action)
        if not command.is_motion:
            return self._call(self._gripper, SetBool.Request(data=bool(command.grip)))
        twist = Twist()
        twist.linear.x, twist.angular.z = command.linear_x, command.angular_z
        self._cmd_pub.publish(twist)
        return True

    def step(self, env: int, action: int) -> StepResult:
        """Send ``action`` and turn the sim's answer into a :class:`StepResult`."""
        if env != 0 or self._plan is None:
            raise ValueError(f"the ros backend has one environment (0), reset before stepping; got env {env}")
        document = self._answer(lambda: self._send(action), ("action",))
        if document is None or document["event"] != "action" or int(document["step"]) <= self._last_step:
            return self._interrupted(action)
        features = self._observation(document)
        task = document.get("task") or {}
        last = self._plan.n_stages - 1
        reward = self.reward.scaled_step_penalty + sum(
            self.reward.completion_reward(int(i), int(i) == last) for i in task.get("completed", []))
        return StepResult(features, reward, bool(task.get("done")), bool(task.get("success")),
                          {"event": (document.get("outcome") or {}).get("event"),
                           "subtask_index": task.get("subtask_index"), "reason": task.get("reason")})

    def _interrupted(self, action: int) -> StepResult:
        """The sim did not answer (or restarted): start over from a fresh episode and say so."""
        assert self._plan is not None
        self.interruptions += 1
        self.node.get_logger().warning(f"the sim did not answer action {action} within "
                                       f"{self.config.answer_timeout:.0f} s, or restarted; waiting for it and "
                                       f"resetting (interruption {self.interruptions})")
        features, _ = self._start_episode(self._plan)
        return StepResult(features, self.reward.scaled_step_penalty, False, False, {"interrupted": True})

    def close(self) -> None:
        """Leave the robot still."""
        self._cmd_pub.publish(Twist())

"""The ``ros`` environment backend of the trainer: one running sim node, driven over ROS.

It implements :class:`icl_policy_node.training.trainer.EnvBackend` with ``n_envs = 1``:

* ``reset(env, plan, seed)`` publishes the episode's plan with the run's :class:`RewardConfig`
  (a :class:`~icl_sim_node.core.sim_state.TaskRequest`) on ``task_topic`` (latched; start the
  sim with ``-p stages_topic:=<task_topic>``), waits until the sim's ``/sim/state`` has taken it,
  calls ``/sim/reset`` and returns the features of the frame that answers. The start pose comes
  from the sim's own generator (its ``seed`` parameter), so ``seed`` is not used.
* ``step(env, action)`` publishes the Twist of a motion or calls the sim's interaction service of
  the action (``/gripper``, ``/open``, ``/toggle``, ``/fill``, ``/pour``, ``/wash``), waits for the
  ``"action"`` document and the frame that answer it and reports the reward the sim paid
  (``SimState.reward``: the sim pays with the config that came with the plan).

The sim answers every action and reset with exactly one frame and one state document (a plan
gets a document, and a frame only when it restarts an episode that had not moved yet), and the
trainer sends one request at a time, so an answer is the first (frame, document) pair of
:class:`~icl_sim_node.core.sim_state.FramePairing` (for a plan: the first document) of a step
beyond the newest document before the request. If no answer comes within ``answer_timeout`` (the sim died or
stalls), the backend logs it, waits for the sim to come back, resets it and goes on from the new
start state (the interrupted step is reported in ``info["interrupted"]``); a restarted sim is
recognised by its step counter going back. Callbacks run in the node's executor; the backend's
methods run in the training thread and wait on a condition variable.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from geometry_msgs.msg import Twist
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import Trigger

from icl_common.core import topics
from icl_common.core.log_text import clip
from icl_common.core.parameters import check_bounds, parameter
from icl_instruction_node.core.plan import Plan
from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS, SUBSCRIPTION_QOS_CHOICES, MatchingSubscription
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.sim_state import FramePairing, SimState, SimStateError, TaskRequest

from icl_policy_node.core.encoders import FrozenEncoder
from icl_policy_node.core.commands import FrameError, command_for_action, image_from_fields
from icl_policy_node.ros.policy_node import interaction_clients, interaction_request
from icl_policy_node.training.backend import StepResult


class BackendStopped(RuntimeError):
    """The node is shutting down; the training thread must stop."""


@dataclass(frozen=True)
class RosBackendConfig:
    """Topics, services and timeouts of the ROS backend."""

    task_topic: str = parameter(topics.TRAINING_TASK_TOPIC, "ros backend: each episode's plan and reward out "
                                                            "(latched; start the sim with stages_topic:=training/task)")
    image_topic: str = parameter(topics.CAMERA_TOPIC, "ros backend: the sim's camera frames in")
    state_topic: str = parameter(topics.SIM_STATE_TOPIC, "ros backend: the sim's state documents in")
    cmd_vel_topic: str = parameter(topics.CMD_VEL_TOPIC, "ros backend: motion commands out (Twist)")
    gripper_service: str = parameter(topics.GRIPPER_SERVICE, "ros backend: the sim's gripper service")
    reset_service: str = parameter(topics.SIM_RESET_SERVICE, "ros backend: the sim's reset service")
    answer_timeout: float = parameter(10.0, "ros backend: seconds for the sim to answer one request before the "
                                            "episode is restarted", above=0.0)
    retry_period: float = parameter(2.0, "ros backend: seconds between looks for a sim that went away", above=0.0)
    camera_qos: str = parameter("auto", "ros backend: QoS of the camera subscription: auto (follow what the "
                                        "publishers offer), sensor_data, reliable or latched",
                                choices=tuple(SUBSCRIPTION_QOS_CHOICES))

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.camera_qos not in SUBSCRIPTION_QOS_CHOICES:
            raise ValueError(f"camera_qos {self.camera_qos!r} is not supported; choose one of "
                             f"{', '.join(SUBSCRIPTION_QOS_CHOICES)}")


Pair = tuple[np.ndarray, SimState]


class RosBackend:
    """:class:`~icl_policy_node.training.trainer.EnvBackend` on a sim node (see the module docstring)."""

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
        self._changed = threading.Condition()  # guards the three below; notified when one changes
        self._pairing: FramePairing[np.ndarray] = FramePairing()
        self._state: SimState | None = None  # the newest document
        self._pair: Pair | None = None  # the newest (frame, document) pair
        self._plan: Plan | None = None  # the plan of the running episode
        self._sent: Plan | None = None  # the plan last published (with self.reward)
        self._task_pub = node.create_publisher(String, config.task_topic, LATCHED_QOS)
        self._cmd_pub = node.create_publisher(Twist, config.cmd_vel_topic, COMMAND_QOS)
        self._services = interaction_clients(node, config.gripper_service)
        self._reset = node.create_client(Trigger, config.reset_service)
        node.create_subscription(String, config.state_topic, self._on_state, LATCHED_QOS)
        self.camera = MatchingSubscription(node, Image, config.image_topic, self._on_image, 1, config.camera_qos)

    def use(self, encoder: FrozenEncoder, reward: RewardConfig, image_size: int) -> "RosBackend":
        """Set the run's frozen encoder, reward and camera size (what a backend factory does)."""
        self.encoder, self.feature_dim, self.reward, self.image_size = encoder, encoder.feature_dim, reward, image_size
        return self

    # --- executor thread -------------------------------------------------------------------
    def _on_state(self, msg: String) -> None:
        try:
            state = SimState.from_json(msg.data)
        except SimStateError as error:
            state = self.node.resolve_topic_name(self.config.state_topic)
            self.node.get_logger().error(f"ignoring {state}: {clip(str(error))}", throttle_duration_sec=2.0)
            return
        with self._changed:
            if self._state is not None and state.step <= self._state.step:
                if state.step == self._state.step:
                    return  # the same document delivered again
                self._pairing.forget()  # a restarted sim counts from 1 again
            self._state = state
            pair = self._pairing.add_state(state)
            if pair is not None:
                self._pair = pair
            self._changed.notify_all()

    def _on_image(self, msg: Image) -> None:
        try:
            image = image_from_fields(msg.encoding, msg.height, msg.width, msg.step, msg.data, self.image_size)
        except FrameError as error:
            self.node.get_logger().warning(f"skipped frame: {clip(str(error))}", throttle_duration_sec=2.0)
            return
        with self._changed:
            pair = self._pairing.add_frame((msg.header.stamp.sec, msg.header.stamp.nanosec), image)
            if pair is not None:
                self._pair = pair
                self._changed.notify_all()

    # --- training thread -------------------------------------------------------------------
    def _wait(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``condition()`` holds (True) or ``timeout`` passes (False)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not condition():
                if self.stop.is_set():
                    raise BackendStopped("stop requested")
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.2))
        return True

    def _answer(self, request: Callable[[], bool], newest: Callable[[], SimState | None]) -> bool:
        """Send ``request()`` (False: it could not be sent) and wait until ``newest()`` (the newest
        paired, or any, document) is the sim's answer: of a step beyond the newest document's before
        the request. False when none came within ``answer_timeout``."""
        with self._changed:
            after = self._state.step if self._state is not None else 0

        def answered() -> bool:
            state = newest()
            return state is not None and state.step > after

        return request() and self._wait(answered, self.config.answer_timeout)

    def _paired(self) -> SimState | None:
        """The document of the newest pair."""
        return self._pair[1] if self._pair is not None else None

    def _answer_pair(self, request: Callable[[], bool]) -> Pair | None:
        """Send ``request()`` and return the (frame, document) pair that answers it, or None."""
        if not self._answer(request, self._paired):
            return None
        with self._changed:
            return self._pair

    def _call(self, client: Any, request: Any) -> bool:
        """Call a service and wait for its response; False (and a warning naming the service) when it
        is not there or does not answer within ``answer_timeout``."""
        if not client.wait_for_service(timeout_sec=self.config.answer_timeout):
            self.node.get_logger().warning(f"{client.srv_name} not available after {self.config.answer_timeout:.0f} s")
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
                self.node.get_logger().warning(f"{client.srv_name} did not answer within "
                                               f"{self.config.answer_timeout:.0f} s; the call is given up")
                return False
        return future.result() is not None

    def _features(self, pair: Pair) -> np.ndarray:
        """Frozen features of a pair's frame."""
        assert self.encoder is not None
        return self.encoder.encode(pair[0][None])[0]

    def _publish_plan(self, plan: Plan) -> bool:
        self._task_pub.publish(String(data=TaskRequest(plan, self.reward).to_json()))
        self._sent = plan
        return True

    def _has_task(self, state: SimState | None, plan: Plan) -> bool:
        """Whether ``state`` says the sim verifies ``plan``, as this backend sent it (with its reward)."""
        return state is not None and state.task is not None and state.task.plan == plan and self._sent == plan

    def _start_episode(self, plan: Plan) -> Pair:
        """Give the sim ``plan`` (when it is not its task yet) and reset it, retrying until it answers."""
        while True:
            with self._changed:
                taken = self._has_task(self._state, plan)
            if taken or self._answer(lambda: self._publish_plan(plan), lambda: self._state):
                pair = self._answer_pair(lambda: self._call(self._reset, Trigger.Request()))
                if pair is not None and pair[1].event == "reset" and self._has_task(pair[1], plan):
                    return pair
            task = self.node.resolve_topic_name(self.config.task_topic)
            reset = self.node.resolve_service_name(self.config.reset_service)
            self.node.get_logger().warning(
                f"the sim did not take the plan {plan.text!r} on {task} or did not answer {reset} (is it running, "
                f"with stages_topic:={task}?); retrying in {self.config.retry_period:.0f} s")
            if self.stop.wait(self.config.retry_period):
                raise BackendStopped("stop requested")

    def reset(self, env: int, plan: Plan, seed: int, layout: str | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start ``plan`` on the sim (``env`` must be 0; the start pose is the sim's business; the
        layout is the sim's own, so a run with several training layouts is refused)."""
        if env != 0:
            raise ValueError(f"the ros backend has one environment (0), got env {env}")
        if layout is not None:
            raise ValueError(f"the ros backend drives one sim, in the sim's own layout; it cannot move an episode "
                             f"to layout {layout!r} (train several layouts with backend=inprocess)")
        self._plan = plan
        self._wait(lambda: self._state is not None, self.config.answer_timeout)  # the sim's latched state
        pair = self._start_episode(plan)
        return self._features(pair), {"start_pose": pair[1].ground_truth["pose"], "state_key": pair[1].state_key}

    def _send(self, action: int) -> bool:
        command = command_for_action(action)
        if not command.is_motion:
            return self._call(self._services[command.service], interaction_request(command))
        twist = Twist()
        twist.linear.x, twist.angular.z = command.linear_x, command.angular_z
        self._cmd_pub.publish(twist)
        return True

    def step(self, env: int, action: int) -> StepResult:
        """Send ``action`` and turn the sim's answer into a :class:`StepResult`."""
        if env != 0 or self._plan is None:
            raise ValueError(f"the ros backend has one environment (0), reset before stepping; got env {env}")
        pair = self._answer_pair(lambda: self._send(action))
        if pair is None or pair[1].event != "action" or not self._has_task(pair[1], self._plan):
            return self._interrupted(action)  # no answer, a restarted sim's first state or another task
        state, task = pair[1], pair[1].task
        assert task is not None  # _has_task
        return StepResult(self._features(pair), state.reward, task.done, task.success,
                          {"event": (state.outcome or {}).get("event"), "subtask_index": task.subtask_index,
                           "reason": task.reason})

    def _interrupted(self, action: int) -> StepResult:
        """The sim did not answer (or restarted): start over from a fresh episode and say so."""
        assert self._plan is not None
        self.interruptions += 1
        self.node.get_logger().warning(f"the sim did not answer action {action} within "
                                       f"{self.config.answer_timeout:.0f} s, or restarted; waiting for it and "
                                       f"resetting (interruption {self.interruptions})")
        pair = self._start_episode(self._plan)
        return StepResult(self._features(pair), self.reward.scaled_step_penalty, False, False, {"interrupted": True})

    def close(self) -> None:
        """Leave the robot still."""
        self._cmd_pub.publish(Twist())

"""The ``icl_policy`` node: camera frame + plan -> MDQN action -> ``/cmd_vel`` Twist or a service call.

``ros2 run icl_policy_node policy_node --ros-args -p checkpoint:=model.pt -p stage:=-1``

It acts once on each camera frame paired with its ``/sim/state`` document (by stamp, see
:class:`~icl_sim_node.core.sim_state.FramePairing`) while that pair shows the sim's current state
and the sim has answered its previous action (one action in flight, see
:mod:`icl_policy_node.core.policy_episode`), publishes ``/policy/status`` after
every decision (after its command) and stops at success, failure or ``max_steps`` (a zero Twist).
A frame that arrives before its document is decided on at once, and the command goes out when
the document confirms the pair; a document that arrived during the decision is taken at once,
without a round of the executor in between (docs/ros.md, "Latency"). The status is JSON without
NaN (a Q-value that is not finite is null). A live ``stage`` set is refused, with the reason,
unless the plan in force has that stage and the loaded model the actions it needs. The checkpoint is
polled by mtime and reloaded when it changes; a missing, corrupt or refused file (weights that do
not fit its config, non-finite weights) is logged and waited for.
Bad frames and documents are logged and skipped. Actions 3..9 are calls of the sim's
interaction services (``/gripper``, ``/open``, ``/toggle``, ``/fill``, ``/pour``, ``/wash``:
:func:`~icl_policy_node.core.commands.command_for_action`), one client each. Service calls are
asynchronous; the executor never blocks, and a call unanswered after ``answer_timeout`` is given
up. One warning at start says when other hosts can reach the domain (docs/security.md).

With ``mode:=camera`` (a real robot or Gazebo: a camera and no ``/sim/state``) it acts on camera
frames alone: one action per frame received after the previous action, at least
``min_action_period`` apart (:class:`~icl_policy_node.core.policy_episode.FramePacer`); an episode
ends after ``max_steps`` or with the next plan, and nothing verifies the task (the status says
``"verified": false``). The camera subscription's QoS follows the publishers by default
(``camera_qos:=auto``, :class:`~icl_common.ros.nodes.MatchingSubscription`): latched from the
sim, best-effort from a camera driver or ``ros2 bag play``.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from geometry_msgs.msg import Twist
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import InvalidHandle
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from icl_instruction_node.core.plan import InstructionError, Plan
from icl_common.core.log_text import clip
from icl_common.ros.nodes import (COMMAND_QOS, LATCHED_QOS, MatchingSubscription, declare_config, run_node,
                                  warn_if_domain_open)
from icl_policy_node.core.policy_config import PolicyNodeConfig
from icl_policy_node.core.policy_episode import EpisodeTracker, FramePacer, stage_index
from icl_policy_node.core.devices import resolve_device
from icl_policy_node.core.feature_history import FeatureHistory
from icl_policy_node.core.loop_guard import LoopGuard
from icl_policy_node.core.policy import Policy
from icl_policy_node.core.policy_loader import CheckpointWatcher
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path
from icl_policy_node.core.commands import ACTION_NAMES, Command, FrameError, command_for_action, image_from_fields
from icl_sim_node.core.sim_state import FramePairing, SimState, SimStateError, Stamp
from icl_sim_node.ros.sim_node import interaction_services


#: Camera queue: deep enough that a burst of other (e.g. malformed) frames cannot push the sim's
#: one good frame out of the queue.
CAMERA_DEPTH = 50
#: Most ``/sim/state`` documents taken at once after an early decision (:meth:`PolicyNode._take_waiting_states`).
WAITING_STATES_TAKEN = 4


class PolicyNode(Node):
    """Runs a loaded checkpoint on the camera stream for the current plan (see the module docstring)."""

    def __init__(self, context: Context | None = None) -> None:
        super().__init__("icl_policy", context=context)
        warn_if_domain_open(self)
        self.config = declare_config(self, PolicyNodeConfig, on_change=self._on_config)
        self.add_on_set_parameters_callback(self._check_stage)
        torch.set_num_threads(self.config.torch_threads)
        self.tracker = EpisodeTracker(self.config.max_steps, self.config.stage, verified=self.config.mode == "sim")
        self._guard = LoopGuard() if self.config.loop_guard else None
        self._history: FeatureHistory | None = None  # the episode's frames, for a model that reads several
        self._memory_episode = -1  # the tracker episode the guard's and the history's memory belong to
        self._pacer: FramePacer[np.ndarray] = FramePacer(self.config.min_action_period)
        self._pace_timer: Any = None
        resolve_device(self.config.device)  # a missing GPU is a clear error at start, not at the first load
        self.watcher = CheckpointWatcher(Path(self.config.checkpoint or shipped_checkpoint_path()), self.config.device)
        self._pairing: FramePairing[np.ndarray] = FramePairing()
        self._pair: tuple[np.ndarray, SimState] | None = None  # the current state's pair, until acted on
        # decided on arrival: (stamp, policy, plan, decision, the history it was decided on, its copy with the frame)
        self._early: tuple[Stamp, Policy, Plan, tuple[int, list[float]], FeatureHistory | None,
                           FeatureHistory | None] | None = None
        self._early_after = -1  # the sim step after whose document a frame was last decided early
        self._view_step = 0  # the step of the newest document that came with a frame
        self._sent_at = 0.0  # monotonic time of the last action
        self._call: tuple[Any, Any] | None = None  # (client, future) of the last service call
        self.skipped_frames = 0
        self.cmd_pub = self.create_publisher(Twist, self.config.cmd_vel_topic, COMMAND_QOS)
        self.status_pub = self.create_publisher(String, self.config.status_topic, LATCHED_QOS)
        self.service_clients = interaction_clients(self, self.config.gripper_service)
        # the sim's topics are latched: a policy that starts later still gets the current frame
        self._state_subscription = None
        if self.tracker.verified:
            self._state_subscription = self.create_subscription(String, self.config.state_topic, self._on_state,
                                                                LATCHED_QOS)
        self.create_subscription(String, self.config.stages_topic, self._on_plan, LATCHED_QOS)
        self.camera = MatchingSubscription(self, Image, self.config.image_topic, self._on_image, CAMERA_DEPTH,
                                           self.config.camera_qos)
        self.create_timer(self.config.reload_period, self._on_timer)
        self._poll_checkpoint()

    def _on_config(self, config: PolicyNodeConfig) -> None:
        """A live parameter change (``declare_config`` validated it): ``stage`` applies to the next
        plan, ``max_steps`` and ``answer_timeout`` at once."""
        self.config = config
        self.tracker.requested_stage, self.tracker.max_steps = config.stage, config.max_steps

    def _check_stage(self, changed: list[Parameter]) -> SetParametersResult:
        """Refuse a ``stage`` set that :meth:`stage_problem` finds wrong, with its reason."""
        for parameter in changed:
            if parameter.name == "stage" and isinstance(parameter.value, int) and not isinstance(parameter.value, bool):
                problem = self.stage_problem(parameter.value)
                if problem is not None:
                    return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def stage_problem(self, stage: int) -> str | None:
        """Why ``stage`` cannot run now (None if it can): the plan in force lacks it, or its plan
        needs more actions than the loaded model has. Without a plan only the config's bound
        (:data:`~icl_instruction_node.core.plan.MAX_SUBTASKS` stages) applies."""
        plan = self.tracker.plan
        if plan is None:
            return None
        try:
            index = stage_index(stage, plan)
        except ValueError as error:
            return f"{error}: the plan in force is '{clip(plan.model_text)}'"
        policy = self.watcher.policy
        needed = plan.stage(index).n_actions
        if policy is not None and needed > policy.n_actions:
            return (f"stage {stage} of the plan in force needs {needed} actions, but the loaded model has "
                    f"{policy.n_actions}; it can run stages of up to {policy.n_actions} actions")
        return None

    # --- inputs ---------------------------------------------------------------------------
    def _on_timer(self) -> None:
        self._poll_checkpoint()
        self._expire_unanswered_action()

    def _poll_checkpoint(self) -> None:
        """Load the checkpoint when its file appears or changes; keep the old one on a bad file."""
        outcome = self.watcher.poll()
        if outcome.loaded:
            self.get_logger().info(f"loaded checkpoint {self.watcher.path} ({outcome.message})")
            self._publish_status(None, None)
            self._act_if_ready()
        elif outcome.message:
            self.get_logger().error(f"{outcome.message}; waiting for a good file")

    def _on_plan(self, msg: String) -> None:
        try:
            self.tracker.set_plan(Plan.from_json(msg.data))
        except (InstructionError, ValueError) as error:
            stages = self.resolve_topic_name(self.config.stages_topic)
            self.get_logger().error(f"ignoring plan on {stages}: {clip(str(error))}")
            return
        self.get_logger().info(f"new plan, running stage {self.tracker.stage_index}: "
                               f"'{clip(self.tracker.stage_plan.model_text)}'")
        self._publish_status(None, None)
        self._act_if_ready()

    def _on_state(self, msg: String) -> None:
        try:
            state = SimState.from_json(msg.data)
        except SimStateError as error:
            self.get_logger().error(f"ignoring {self.resolve_topic_name(self.config.state_topic)}: {clip(str(error))}",
                                    throttle_duration_sec=2.0)
            return
        was_done, last_step = self.tracker.done, self.tracker.sim_step
        change = self.tracker.on_sim_state(state)
        if change == "duplicate":
            return
        if change:
            self.get_logger().info(f"sim {change} (state {state.step} after {last_step}, episode "
                                   f"{state.episode}): new episode")
        if change == "restart":
            self._pairing.forget()
        if state.has_frame:  # a new view: the pair of the one before is no longer the current state
            self._view_step = state.step
            self._pair = self._pairing.add_state(state)
        if self.tracker.done and not was_done:
            self._stop()
        self._act_if_ready()

    def _on_image(self, msg: Image) -> None:
        policy = self.watcher.policy
        try:
            image = image_from_fields(msg.encoding, msg.height, msg.width, msg.step, msg.data,
                                      policy.config.task.image_size if policy is not None else None)
        except FrameError as error:
            self.skipped_frames += 1
            self.get_logger().warning(f"skipped frame ({self.skipped_frames} so far): {clip(str(error))}",
                                      throttle_duration_sec=1.0)
            return
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if not self.tracker.verified:
            if self._pacer.add_frame(stamp, image):
                self._act_if_ready()
            return
        pair = self._pairing.add_frame(stamp, image)
        if pair is None:
            self._decide_early(stamp, image)
            self._take_waiting_states()
        elif pair[1].step == self._view_step:  # else a late frame of an older view
            self._pair = pair
            self._act_if_ready()

    def _decide_early(self, stamp: Stamp, image: np.ndarray) -> None:
        """Sim mode: decide on a frame whose document is still on its way (the sim sends the frame
        first), so that only the command is left to send when it comes (docs/ros.md, "Latency").
        At most one frame per sim document is decided early, so a flood of frames costs no more."""
        policy = self.watcher.policy
        if policy is None or self.tracker.plan is None or self.tracker.done or self._early_after == self.tracker.sim_step:
            return
        self._early_after = self.tracker.sim_step
        plan, history = self.tracker.stage_plan, self._episode_history(policy)
        trial = history.copy() if history is not None else None  # kept only if the decision is used
        try:
            self._early = (stamp, policy, plan, policy.act(image, plan, history=trial), history, trial)
        except ValueError:
            return  # acting on it says why

    def _take_waiting_states(self) -> None:
        """Sim mode: handle the ``/sim/state`` documents that arrived while a frame was decided on
        at once, without a round of the executor in between (the document that confirms the frame
        is usually among them, and the command goes out now; docs/ros.md, "Latency"). The
        subscription keeps one document, so this takes a few at most."""
        subscription = self._state_subscription
        for _ in range(WAITING_STATES_TAKEN):
            try:
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            except InvalidHandle:  # the node is being destroyed
                return
            if taken is None:
                return
            self._on_state(taken[0])

    # --- acting -----------------------------------------------------------------------------
    def _act_if_ready(self) -> None:
        """Act on the frame of :meth:`_frame_to_act_on` if there is a policy, a plan, a running
        episode and no action in flight. The command goes out before the status."""
        policy = self.watcher.policy
        if policy is None or not self.tracker.ready_to_act():
            return
        frame = self._frame_to_act_on()
        if frame is None:
            return
        try:
            action, q_values = self._decide(policy, frame)
            action = self._guarded(frame, action, q_values)
            command = command_for_action(action)
        except ValueError as error:  # a model of another camera size, a stage it was not trained for
            self.get_logger().error(f"the policy cannot act: {clip(str(error))}; waiting for another checkpoint or plan",
                                    throttle_duration_sec=5.0)
            return  # the frame is kept for the next checkpoint or plan
        self._send(command)
        if self.tracker.verified:
            self._pair = None
        else:
            self._pacer.acted(self._sent_at)
        self.tracker.count_action()
        self._publish_status(command.action, q_values)
        if self.tracker.done:
            self._stop()

    def _decide(self, policy: Policy, frame: np.ndarray) -> tuple[int, list[float]]:
        """The policy's action and Q-values for ``frame`` (the early decision, if it was for this
        frame, policy and stage plan)."""
        early, plan, history = self._early, self.tracker.stage_plan, self._episode_history(policy)
        if (self._pair is not None and early is not None and early[0] == self._pair[1].stamp and early[1] is policy
                and early[2] == plan and early[4] is history):
            self._history = early[5]
            return early[3]
        return policy.act(frame, plan, history=history)

    def _episode_history(self, policy: Policy) -> FeatureHistory | None:
        """The episode's frames for a model that reads several (a new history each episode), None
        for a single-frame model."""
        self._follow_episode()
        frames = policy.history_frames
        if frames == 1:
            return None
        if self._history is None or self._history.frames != frames:
            self._history = FeatureHistory(frames)
        return self._history

    def _follow_episode(self) -> None:
        """Forget the loop guard's and the history's memory once the tracker counts a new episode."""
        if self._memory_episode != self.tracker.episodes:
            self._memory_episode = self.tracker.episodes
            self._history = None
            if self._guard is not None:
                self._guard.reset()

    def _guarded(self, frame: np.ndarray, action: int, q_values: list[float]) -> int:
        """With ``loop_guard``, the guard's choice on ``frame`` (its memory is the episode's), else ``action``."""
        if self._guard is None:
            return action
        self._follow_episode()
        return self._guard.choose(frame, q_values, self.tracker.stage_plan.action_ids)

    def _frame_to_act_on(self) -> np.ndarray | None:
        """Sim mode: the frame of the current pair. Camera mode: the newest frame since the last
        action, once ``min_action_period`` has passed (until then a timer waits for it)."""
        if self.tracker.verified:
            return None if self._pair is None else self._pair[0]
        wait = self._pacer.wait_time(time.monotonic())
        if wait == 0.0:
            return self._pacer.pending
        if wait < math.inf and self._pace_timer is None:
            self._pace_timer = self.create_timer(wait, self._on_pace_timer)
        return None

    def _on_pace_timer(self) -> None:
        """One-shot: ``min_action_period`` has passed since the last action."""
        self.destroy_timer(self._pace_timer)
        self._pace_timer = None
        self._act_if_ready()

    def _send(self, command: Command) -> None:
        self._sent_at = time.monotonic()
        if command.is_motion:
            twist = Twist()
            twist.linear.x = command.linear_x
            twist.angular.z = command.angular_z
            self.cmd_pub.publish(twist)
            return
        client = self.service_clients[command.service]
        if not client.service_is_ready():
            self.get_logger().warning(f"{self.resolve_service_name(client.srv_name)} is not available; "
                                      f"{command.name} not sent")
            return
        future = client.call_async(interaction_request(command))
        future.add_done_callback(lambda done, name=command.name: self._on_service_done(done, name))
        self._call = client, future

    def _on_service_done(self, future: Any, name: str) -> None:
        response = future.result()
        if response is not None:
            self.get_logger().info(f"{name}: {'done' if response.success else 'failed'}: {clip(response.message)}")

    def _expire_unanswered_action(self) -> None:
        """Stop waiting for an answer the sim will not give (it died or lost the command)."""
        if self.tracker.in_flight == 0 or time.monotonic() - self._sent_at < self.config.answer_timeout:
            return
        client, future = self._call or (None, None)
        unanswered = future is not None and not future.done()
        given_up = f"the {self.resolve_service_name(client.srv_name)} call is given up, " if unanswered else ""
        self.get_logger().warning(f"no answer from the sim {self.config.answer_timeout:.1f} s after the last action; "
                                  f"{given_up}acting on the next frame")
        self.tracker.forget_in_flight()
        if unanswered:
            client.remove_pending_request(future)
        self._call = None
        self._act_if_ready()

    # --- outputs ----------------------------------------------------------------------------
    def _publish_status(self, action: int | None, q_values: Any) -> None:
        has_plan = self.tracker.plan is not None
        status = {
            "stage": self.tracker.stage_index if has_plan else None,
            "stage_text": self.tracker.stage_plan.model_text if has_plan else None,
            "action": action,
            "action_name": ACTION_NAMES[action] if action is not None else None,
            "q_values": [finite_or_none(q) for q in q_values] if q_values is not None else None,
            "step": self.tracker.step,
            "episode": self.tracker.episodes,
            "done": self.tracker.done,
            "reason": self.tracker.reason,
            "skipped_frames": self.skipped_frames,
            "checkpoint_loads": self.watcher.loads,
            "mode": self.config.mode,
            "verified": self.tracker.verified,
            "loop_guard_overrides": self._guard.overrides if self._guard is not None else None,
        }
        self.status_pub.publish(String(data=json.dumps(status, allow_nan=False)))  # always valid JSON

    def _stop(self) -> None:
        """The episode is over: say so and leave the robot still."""
        self.get_logger().info(f"episode over: {self.tracker.reason} after {self.tracker.step} steps")
        self._publish_status(None, None)
        self.cmd_pub.publish(Twist())

    def on_shutdown(self) -> None:
        """Leave the robot still: publish a zero Twist and wait (1 s at most) until it is delivered."""
        self.cmd_pub.publish(Twist())
        self.cmd_pub.wait_for_all_acked(Duration(seconds=1.0))


def finite_or_none(value: float) -> float | None:
    """A Q-value for the status JSON: rounded to 4 places, None where it is not finite (JSON has no NaN)."""
    value = float(value)
    return round(value, 4) if math.isfinite(value) else None


def interaction_clients(node: Node, gripper_service: str) -> dict[str, Any]:
    """One client on ``node`` per sim interaction service, by the service's default name (the
    gripper's at ``gripper_service``): what :attr:`Command.service` names."""
    return {service: node.create_client(service_type, name)
            for service, (name, service_type) in interaction_services(gripper_service).items()}


def interaction_request(command: Command) -> SetBool.Request | Trigger.Request:
    """The request of a service command: a SetBool with its ``data``, else a Trigger."""
    return Trigger.Request() if command.data is None else SetBool.Request(data=command.data)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``policy_node``; a bad parameter exits with status 2 and says which."""
    return run_node(PolicyNode, "policy_node", argv)


if __name__ == "__main__":
    sys.exit(main())

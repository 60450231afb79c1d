"""The ``icl_policy`` node: camera frame + plan -> MDQN action -> ``/cmd_vel`` Twist or ``/gripper`` call.

``ros2 run icl_policy_node policy_node --ros-args -p checkpoint:=model.pt -p stage:=-1``

It acts once on each camera frame paired with its ``/sim/state`` document (by stamp, see
:class:`~icl_sim_node.core.sim_state.FramePairing`) while that pair shows the sim's current state
and the sim has answered its previous action (one action in flight, see
:mod:`icl_policy_node.core.policy_episode`), publishes ``/policy/status`` after
every decision and stops at success, failure or ``max_steps`` (a zero Twist). The checkpoint is
polled by mtime and reloaded when it changes; a missing or corrupt file is logged and waited for.
Bad frames and documents are logged and skipped. Gripper calls are asynchronous; the executor never blocks,
and a call unanswered after ``answer_timeout`` is given up. One warning at start says when other
hosts can reach the domain (docs/security.md).
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from geometry_msgs.msg import Twist
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool

from icl_common.core import topics
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_common.core.log_text import clip
from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS, declare_config, run_node, warn_if_domain_open
from icl_policy_node.core.policy_episode import EpisodeTracker
from icl_policy_node.core.devices import resolve_device
from icl_policy_node.core.policy_loader import CheckpointWatcher
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path
from icl_policy_node.core.commands import ACTION_NAMES, Command, FrameError, command_for_action, image_from_fields
from icl_sim_node.core.sim_state import FramePairing, SimState, SimStateError


#: Camera subscription: matches the sim's latched publisher; deep enough that a burst of other
#: (e.g. malformed) frames cannot push the sim's one good frame out of the queue.
CAMERA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class PolicyNodeConfig:
    """Parameters of the policy node (each field is a ROS parameter with this default)."""

    checkpoint: str = str(shipped_checkpoint_path())
    stage: int = -1  # which curriculum stage of the plan to run; -1 = the full plan
    max_steps: int = 200
    image_topic: str = topics.CAMERA_TOPIC
    stages_topic: str = topics.STAGES_TOPIC
    state_topic: str = topics.SIM_STATE_TOPIC
    cmd_vel_topic: str = topics.CMD_VEL_TOPIC
    status_topic: str = topics.POLICY_STATUS_TOPIC
    gripper_service: str = topics.GRIPPER_SERVICE
    reload_period: float = 1.0  # seconds between checkpoint mtime polls
    answer_timeout: float = 5.0  # seconds to wait for the sim's answer to an action before going on
    torch_threads: int = 1  # intra-op threads of the MDQN (more only slow one frame down on a busy CPU)
    device: str = "auto"  # where the encoder and the MDQN run: auto (a GPU if present), cpu or cuda


class PolicyNode(Node):
    """Runs a loaded checkpoint on the camera stream for the current plan (see the module docstring)."""

    def __init__(self, context: Context | None = None) -> None:
        super().__init__("icl_policy", context=context)
        warn_if_domain_open(self)
        self.config = declare_config(self, PolicyNodeConfig)
        if min(self.config.max_steps, self.config.reload_period, self.config.answer_timeout,
               self.config.torch_threads) <= 0:
            raise ValueError(f"max_steps, reload_period, answer_timeout and torch_threads must be > 0, "
                             f"got {self.config}")
        torch.set_num_threads(self.config.torch_threads)
        self.tracker = EpisodeTracker(self.config.max_steps, self.config.stage)
        resolve_device(self.config.device)  # a missing GPU is a clear error at start, not at the first load
        self.watcher = CheckpointWatcher(Path(self.config.checkpoint), self.config.device)
        self._pairing: FramePairing[np.ndarray] = FramePairing()
        self._pair: tuple[np.ndarray, SimState] | None = None  # the current state's pair, until acted on
        self._view_step = 0  # the step of the newest document that came with a frame
        self._sent_at = 0.0  # monotonic time of the last action
        self._gripper_future: Any = None
        self.skipped_frames = 0
        self.cmd_pub = self.create_publisher(Twist, self.config.cmd_vel_topic, COMMAND_QOS)
        self.status_pub = self.create_publisher(String, self.config.status_topic, LATCHED_QOS)
        self.gripper = self.create_client(SetBool, self.config.gripper_service)
        # the sim's topics are latched: a policy that starts later still gets the current frame
        self.create_subscription(String, self.config.state_topic, self._on_state, LATCHED_QOS)
        self.create_subscription(String, self.config.stages_topic, self._on_plan, LATCHED_QOS)
        self.create_subscription(Image, self.config.image_topic, self._on_image, CAMERA_QOS)
        self.create_timer(self.config.reload_period, self._on_timer)
        self._poll_checkpoint()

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
            self.get_logger().error(f"ignoring plan on {self.config.stages_topic}: {clip(str(error))}")
            return
        self.get_logger().info(f"new plan, running stage {self.tracker.stage_index}: "
                               f"'{clip(self.tracker.stage_plan.model_text)}'")
        self._publish_status(None, None)
        self._act_if_ready()

    def _on_state(self, msg: String) -> None:
        try:
            state = SimState.from_json(msg.data)
        except SimStateError as error:
            self.get_logger().error(f"ignoring {self.config.state_topic}: {clip(str(error))}",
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
                                      policy.config.image_size if policy is not None else None)
        except FrameError as error:
            self.skipped_frames += 1
            self.get_logger().warning(f"skipped frame ({self.skipped_frames} so far): {error}",
                                      throttle_duration_sec=1.0)
            return
        pair = self._pairing.add_frame((msg.header.stamp.sec, msg.header.stamp.nanosec), image)
        if pair is not None and pair[1].step == self._view_step:  # else a late frame of an older view
            self._pair = pair
            self._act_if_ready()

    # --- acting -----------------------------------------------------------------------------
    def _act_if_ready(self) -> None:
        """Act on the current pair if there is a policy, a plan, a running episode and no action in flight."""
        policy = self.watcher.policy
        if self._pair is None or policy is None or not self.tracker.ready_to_act():
            return
        frame, _ = self._pair
        try:
            action, q_values = policy.act(frame, self.tracker.stage_plan)
            command = command_for_action(action)
        except ValueError as error:  # a model of another camera size, a stage it was not trained for
            self.get_logger().error(f"the policy cannot act: {error}; waiting for another checkpoint or plan",
                                    throttle_duration_sec=5.0)
            return  # the pair is kept for the next checkpoint or plan
        self._pair = None
        self._send(command)
        self.tracker.count_action()
        self._publish_status(command.action, q_values)
        if self.tracker.done:
            self._stop()

    def _send(self, command: Command) -> None:
        self._sent_at = time.monotonic()
        if command.is_motion:
            twist = Twist()
            twist.linear.x = command.linear_x
            twist.angular.z = command.angular_z
            self.cmd_pub.publish(twist)
            return
        if not self.gripper.service_is_ready():
            self.get_logger().warning(f"{self.config.gripper_service} is not available; {command.name} not sent")
            return
        self._gripper_future = self.gripper.call_async(SetBool.Request(data=bool(command.grip)))
        self._gripper_future.add_done_callback(lambda future, name=command.name: self._on_gripper_done(future, name))

    def _on_gripper_done(self, future: Any, name: str) -> None:
        response = future.result()
        if response is not None:
            self.get_logger().info(f"{name}: {'done' if response.success else 'failed'}: {clip(response.message)}")

    def _expire_unanswered_action(self) -> None:
        """Stop waiting for an answer the sim will not give (it died or lost the command)."""
        if self.tracker.in_flight == 0 or time.monotonic() - self._sent_at < self.config.answer_timeout:
            return
        unanswered = self._gripper_future is not None and not self._gripper_future.done()
        given_up = f"the {self.config.gripper_service} call is given up, " if unanswered else ""
        self.get_logger().warning(f"no answer from the sim {self.config.answer_timeout:.1f} s after the last action; "
                                  f"{given_up}acting on the next frame")
        self.tracker.forget_in_flight()
        if unanswered:
            self.gripper.remove_pending_request(self._gripper_future)
        self._gripper_future = None
        self._act_if_ready()

    # --- outputs ----------------------------------------------------------------------------
    def _publish_status(self, action: int | None, q_values: Any) -> None:
        has_plan = self.tracker.plan is not None
        status = {
            "stage": self.tracker.stage_index if has_plan else None,
            "stage_text": self.tracker.stage_plan.model_text if has_plan else None,
            "action": action,
            "action_name": ACTION_NAMES[action] if action is not None else None,
            "q_values": [round(float(q), 4) for q in q_values] if q_values is not None else None,
            "step": self.tracker.step,
            "episode": self.tracker.episodes,
            "done": self.tracker.done,
            "reason": self.tracker.reason,
            "skipped_frames": self.skipped_frames,
            "checkpoint_loads": self.watcher.loads,
        }
        self.status_pub.publish(String(data=json.dumps(status)))

    def _stop(self) -> None:
        """The episode is over: say so and leave the robot still."""
        self.get_logger().info(f"episode over: {self.tracker.reason} after {self.tracker.step} steps")
        self._publish_status(None, None)
        self.cmd_pub.publish(Twist())

    def on_shutdown(self) -> None:
        """Leave the robot still: publish a zero Twist and wait (1 s at most) until it is delivered."""
        self.cmd_pub.publish(Twist())
        self.cmd_pub.wait_for_all_acked(Duration(seconds=1.0))


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``policy_node``; a bad parameter exits with status 2 and says which."""
    return run_node(PolicyNode, "policy_node", argv)


if __name__ == "__main__":
    sys.exit(main())

"""The sim node's parameters without rclpy: :class:`SimNodeConfig`, one frozen dataclass with
DESIGN.md's names (what it does with Twists: :mod:`icl_sim_node.core.twist_motion`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from icl_common.core import topics
from icl_sim_node.core.episode import check_start_set
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.twist_motion import MOTION_MODES
from icl_sim_node.core.world import WorldConfig

_WORLD_DEFAULTS = WorldConfig()


@dataclass(frozen=True)
class SimNodeConfig:
    """Parameters of the ``icl_sim`` node (each one is a ROS parameter of the same name).

    ``layout``, ``image_size`` and ``seed`` default to :class:`WorldConfig`'s defaults. ``seed``
    and ``task_stage`` are read again at every ``/sim/reset`` (``ros2 param set`` changes them).
    """

    layout: str = _WORLD_DEFAULTS.layout
    image_size: int = _WORLD_DEFAULTS.image_size
    seed: int = _WORLD_DEFAULTS.seed
    #: which stage of the plan on /instruction/stages the task verifier checks (-1: the whole plan)
    task_stage: int = -1
    #: where resets start (the episode core's split of start poses): train, heldout or all
    start_set: str = "heldout"
    #: the verifier's reward for plans that bring none (ROS parameters reward.step_penalty, ...;
    #: the paper's defaults). The ROS trainer's plans bring their own.
    reward: RewardConfig = RewardConfig()
    motion_mode: str = "discrete"
    #: continuous mode: integration steps per second, and how long a Twist stays in force
    control_rate_hz: float = 20.0
    command_timeout_s: float = 0.5
    #: finite Twist components beyond these are clamped (m/s, rad/s)
    max_linear_speed: float = 1.0
    max_angular_speed: float = 2.0 * math.pi
    camera_topic: str = topics.CAMERA_TOPIC
    odom_topic: str = topics.ODOM_TOPIC
    state_topic: str = topics.SIM_STATE_TOPIC
    cmd_vel_topic: str = topics.CMD_VEL_TOPIC
    stages_topic: str = topics.STAGES_TOPIC
    gripper_service: str = topics.GRIPPER_SERVICE
    reset_service: str = topics.SIM_RESET_SERVICE

    def __post_init__(self) -> None:
        if self.motion_mode not in MOTION_MODES:
            raise ValueError(f"motion_mode {self.motion_mode!r} is not supported; choose one of {MOTION_MODES}")
        check_start_set(self.start_set)
        if self.task_stage < -1:
            raise ValueError(f"task_stage must be -1 (whole plan) or a stage index >= 0, got {self.task_stage}")
        for name in ("control_rate_hz", "command_timeout_s", "max_linear_speed", "max_angular_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")

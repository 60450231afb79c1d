"""What the sim node does with messages, without rclpy: config, Twist -> primitives, odometry, state.

* :class:`SimNodeConfig`: the sim node's parameters (one frozen dataclass, DESIGN.md names).
* :func:`check_twist`: NaN/inf commands are rejected, finite ones clamped to the speed limits.
* :func:`discrete_primitive`: discrete mode, one Twist -> at most one primitive.
* :class:`TwistIntegrator`: continuous mode, velocity integrated at a fixed rate; a primitive is
  emitted each time 0.25 m (forward) or 90 degrees (left/right) have been accumulated.
* :func:`planar_pose`: a grid pose as metric ``(x, y, yaw)`` for ``/odom``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from icl_instruction_node import topics
from icl_sim_node.objects import CELL_SIZE
from icl_sim_node.scene import cell_centre
from icl_sim_node.tasks import RewardConfig
from icl_sim_node.world import WorldConfig

MOTION_MODES: tuple[str, ...] = ("discrete", "continuous")
#: Action ids of DESIGN.md used by the Twist mapping.
FORWARD, LEFT, RIGHT = 0, 1, 2
#: The angle of one turn primitive.
TURN_ANGLE = math.pi / 2
_WORLD_DEFAULTS = WorldConfig()
_REWARD_DEFAULTS = RewardConfig()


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
    #: the verifier's reward (RewardConfig's fields and defaults: DESIGN.md, paper)
    step_penalty: float = _REWARD_DEFAULTS.step_penalty
    stage_rewards: tuple[float, ...] = _REWARD_DEFAULTS.stage_rewards
    reward_scaling: str = _REWARD_DEFAULTS.scaling
    reward_shaping: str = _REWARD_DEFAULTS.shaping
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
        self.reward_config()  # names a bad reward value
        if self.task_stage < -1:
            raise ValueError(f"task_stage must be -1 (whole plan) or a stage index >= 0, got {self.task_stage}")
        for name in ("control_rate_hz", "command_timeout_s", "max_linear_speed", "max_angular_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


    def reward_config(self) -> RewardConfig:
        """The task verifier's :class:`RewardConfig`."""
        return RewardConfig(step_penalty=self.step_penalty, stage_rewards=tuple(self.stage_rewards),
                            scaling=self.reward_scaling, shaping=self.reward_shaping)


@dataclass(frozen=True)
class TwistCheck:
    """The usable ``(linear_x, angular_z)`` of a Twist, or ``None`` and the reason it was rejected."""

    linear_x: float
    angular_z: float
    rejected: str | None = None
    clamped: bool = False


def check_twist(linear: Sequence[float], angular: Sequence[float], config: SimNodeConfig) -> TwistCheck:
    """Reject a Twist with any NaN/inf component; clamp ``linear.x`` / ``angular.z`` to the limits.

    Only ``linear.x`` and ``angular.z`` drive the robot; the other components must still be finite.
    """
    components = (*linear, *angular)
    if not all(math.isfinite(value) for value in components):
        return TwistCheck(0.0, 0.0, rejected=f"Twist with a non-finite component ignored: linear={tuple(linear)}, angular={tuple(angular)}")
    linear_x, angular_z = linear[0], angular[2]
    clamped_linear = max(-config.max_linear_speed, min(config.max_linear_speed, linear_x))
    clamped_angular = max(-config.max_angular_speed, min(config.max_angular_speed, angular_z))
    clamped = (clamped_linear, clamped_angular) != (linear_x, angular_z)
    return TwistCheck(clamped_linear, clamped_angular, clamped=clamped)


def discrete_primitive(linear_x: float, angular_z: float) -> int | None:
    """DESIGN.md's discrete mapping: linear.x > 0 -> forward, else angular.z > 0 -> left, < 0 -> right.

    A zero Twist (or one that only asks to drive backwards, which the world cannot) gives ``None``.
    """
    if linear_x > 0:
        return FORWARD
    if angular_z > 0:
        return LEFT
    if angular_z < 0:
        return RIGHT
    return None


class TwistIntegrator:
    """Continuous mode: integrates the commanded velocity and emits grid primitives.

    Forward distance accumulates only while ``linear.x > 0``; the turn angle accumulates with its
    sign. Each full 0.25 m gives one forward primitive, each full 90 degrees one left or right
    primitive; the remainder is kept. A command that is older than ``command_timeout_s`` counts as
    zero velocity, and a zero velocity drops the remainders (the robot stops where it is).
    """

    def __init__(self, cell_size: float = CELL_SIZE, command_timeout_s: float = 0.5):
        self.cell_size = cell_size
        self.command_timeout_s = command_timeout_s
        self.distance = 0.0
        self.angle = 0.0
        self._command = (0.0, 0.0)
        self._command_time = -math.inf

    def command(self, linear_x: float, angular_z: float, now_s: float) -> None:
        """Set the velocity in force from ``now_s`` on (already checked by :func:`check_twist`)."""
        self._command = (linear_x, angular_z)
        self._command_time = now_s

    def advance(self, dt_s: float, now_s: float) -> list[int]:
        """Integrate over ``dt_s`` seconds ending at ``now_s``; return the primitives completed."""
        linear_x, angular_z = self._command
        if now_s - self._command_time > self.command_timeout_s or (linear_x <= 0 and angular_z == 0):
            self.distance = self.angle = 0.0
            return []
        primitives: list[int] = []
        if linear_x > 0:
            self.distance += linear_x * dt_s
            while self.distance >= self.cell_size:
                self.distance -= self.cell_size
                primitives.append(FORWARD)
        self.angle += angular_z * dt_s
        while abs(self.angle) >= TURN_ANGLE:
            primitives.append(LEFT if self.angle > 0 else RIGHT)
            self.angle -= math.copysign(TURN_ANGLE, self.angle)
        return primitives


def planar_pose(cell_x: int, cell_y: int, heading: int) -> tuple[float, float, float]:
    """Metric ``(x, y, yaw)`` of a grid pose: the cell's centre, yaw = heading * 90 degrees."""
    x, y = cell_centre((cell_x, cell_y))
    return x, y, heading * TURN_ANGLE


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` about +z."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)

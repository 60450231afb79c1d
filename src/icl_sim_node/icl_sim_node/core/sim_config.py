"""The sim node's parameters without rclpy: :class:`SimNodeConfig`, one frozen dataclass with
DESIGN.md's names (what it does with Twists: :mod:`icl_sim_node.core.twist_motion`; which
parameters may change while it runs: docs/ros.md, "Parameters").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from icl_common.core import topics
from icl_common.core.parameters import check_bounds, parameter
from icl_instruction_node.core.plan import MAX_SUBTASKS
from icl_sim_node.core.episode import START_SETS, check_start_set
from icl_sim_node.core.layouts import LAYOUTS
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.twist_motion import MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED, MOTION_MODES
from icl_sim_node.core.world import IMAGE_SIZE_RANGE, WorldConfig

_WORLD_DEFAULTS = WorldConfig()
#: When a live change takes effect: the episode core reads these at a reset (or a plan that
#: restarts the episode), the Twist check at every Twist.
AT_RESET = "at the next /sim/reset"
AT_EPISODE = "at the next /sim/reset or plan"
AT_TWIST = "with the next Twist"
#: Upper bounds of the continuous mode's timer rate and command timeout (read-only parameters).
MAX_CONTROL_RATE_HZ = 1000.0
MAX_COMMAND_TIMEOUT_S = 60.0
#: Upper bound of ``service_queue_depth``: at a few milliseconds a request, 10,000 waiting ones
#: are half a minute of work.
MAX_SERVICE_QUEUE_DEPTH = 10_000


@dataclass(frozen=True)
class SimNodeConfig:
    """Parameters of the ``icl_sim`` node (each one is a ROS parameter of the same name).

    ``layout``, ``image_size`` and ``seed`` default to :class:`WorldConfig`'s defaults. The live
    ones (``seed``, ``task_stage``, ``start_set``, ``reward.*``, the speed limits) may be set while
    the node runs; the node builds its world, timers and endpoints from the others at start.
    """

    layout: str = parameter(_WORLD_DEFAULTS.layout, f"the kitchen layout: {', '.join(LAYOUTS)} or gen:SEED "
                                                    "(a generated kitchen, SEED 0..2147483647; docs/world.md)")
    image_size: int = parameter(_WORLD_DEFAULTS.image_size, "side of the square rgb8 camera frame, pixels",
                                low=IMAGE_SIZE_RANGE[0], high=IMAGE_SIZE_RANGE[1])
    seed: int = parameter(_WORLD_DEFAULTS.seed, "seed of the start-pose generator: a new value reseeds it, the "
                                                "same value continues its sequence", low=0, high=2**32 - 1,
                                                live=AT_RESET)
    task_stage: int = parameter(-1, "which stage of the plan on stages_topic the task verifier checks: -1 = the "
                                    "whole plan, k = its first k+1 subtasks (k below the plan's number of "
                                    "subtasks; a set beyond the plan in force is refused)", low=-1,
                                high=MAX_SUBTASKS - 1, live=AT_RESET)
    start_set: str = parameter("heldout", "where resets start: the episode core's seeded split of start poses",
                               choices=START_SETS, live=AT_EPISODE)
    reward: RewardConfig = parameter(RewardConfig(), "the verifier's reward for plans that bring none (the "
                                                     "paper's defaults; the ROS trainer's plans bring their own)",
                                     live=AT_EPISODE)
    motion_mode: str = parameter("discrete", "discrete: one primitive per Twist; continuous: Twists are "
                                             "velocities, integrated at control_rate_hz", choices=MOTION_MODES)
    control_rate_hz: float = parameter(20.0, "continuous mode: integration steps per second", above=0.0,
                                       high=MAX_CONTROL_RATE_HZ)
    command_timeout_s: float = parameter(0.5, "continuous mode: seconds a Twist stays in force", above=0.0,
                                         high=MAX_COMMAND_TIMEOUT_S)
    max_linear_speed: float = parameter(1.0, "finite linear.x beyond this is clamped (m/s)", above=0.0,
                                        high=MAX_LINEAR_SPEED, live=AT_TWIST)
    max_angular_speed: float = parameter(2.0 * math.pi, "finite angular.z beyond this is clamped (rad/s)",
                                         above=0.0, high=MAX_ANGULAR_SPEED, live=AT_TWIST)
    camera_topic: str = parameter(topics.CAMERA_TOPIC, "camera frames out (sensor_msgs/Image, rgb8, latched)")
    odom_topic: str = parameter(topics.ODOM_TOPIC, "odometry out (nav_msgs/Odometry, latched)")
    state_topic: str = parameter(topics.SIM_STATE_TOPIC, "state documents out (std_msgs/String JSON, latched)")
    cmd_vel_topic: str = parameter(topics.CMD_VEL_TOPIC, "motion commands in (geometry_msgs/Twist)")
    stages_topic: str = parameter(topics.STAGES_TOPIC, "the plan to verify in (std_msgs/String JSON, latched)")
    gripper_service: str = parameter(topics.GRIPPER_SERVICE, "pick up (true) or place (false) (std_srvs/SetBool)")
    reset_service: str = parameter(topics.SIM_RESET_SERVICE, "start a new episode (std_srvs/Trigger)")
    service_queue_depth: int = parameter(1000, "requests each service keeps waiting while it works; a request "
                                               "beyond them is answered at once with success false and a message "
                                               "starting 'busy'", low=1, high=MAX_SERVICE_QUEUE_DEPTH)

    def __post_init__(self) -> None:
        if self.motion_mode not in MOTION_MODES:
            raise ValueError(f"motion_mode {self.motion_mode!r} is not supported; choose one of {MOTION_MODES}")
        check_start_set(self.start_set)
        check_bounds(self)

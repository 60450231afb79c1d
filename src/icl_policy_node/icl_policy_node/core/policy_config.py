"""The policy node's parameters without rclpy: :class:`PolicyNodeConfig`, one frozen dataclass
(docs/ros.md, "Parameters")."""
from __future__ import annotations

from dataclasses import dataclass

from icl_common.core import topics
from icl_common.core.parameters import check_bounds, parameter
from icl_instruction_node.core.plan import MAX_SUBTASKS

from icl_policy_node.core.devices import MAX_TORCH_THREADS

#: The policy node's modes (``mode`` parameter; docs/graph.md).
MODES = ("sim", "camera")
#: The ``camera_qos`` choices (the keys of ``icl_common.ros.nodes.SUBSCRIPTION_QOS_CHOICES``).
CAMERA_QOS_CHOICES = ("auto", "sensor_data", "reliable", "latched")


@dataclass(frozen=True)
class PolicyNodeConfig:
    """Parameters of the ``icl_policy`` node (each field is a ROS parameter with this default).

    ``stage``, ``max_steps`` and ``answer_timeout`` may be set while the node runs
    (``ros2 param set /icl_policy stage 0``); the others are read-only: the node builds its
    checkpoint watcher, timer, torch threads and endpoints from them at start. A ``stage`` set
    while a plan is in force is refused unless that plan has the stage and the loaded model has
    the actions it needs (:meth:`~icl_policy_node.ros.policy_node.PolicyNode.stage_problem`).
    """

    checkpoint: str = parameter(
        "", "the checkpoint file to run ('' = the one shipped with icl_policy_node, trained on the paper's "
        "example); reloaded whenever the file changes")
    stage: int = parameter(
        -1, "which curriculum stage of the plan to run: 0 = the first subtask, -1 = the full plan "
        f"(negative counts from the end); a plan has at most {MAX_SUBTASKS} stages, and a set while a plan "
        "is in force must fit that plan and the loaded model", low=-MAX_SUBTASKS, high=MAX_SUBTASKS - 1,
        live="with the next plan on stages_topic")
    max_steps: int = parameter(
        200, "actions per episode before the policy stops", low=1, high=1_000_000,
        live="at once: the running episode stops once it has taken that many actions")
    image_topic: str = parameter(topics.CAMERA_TOPIC, "camera frames in (sensor_msgs/Image, rgb8)")
    stages_topic: str = parameter(topics.STAGES_TOPIC, "plans in (std_msgs/String, plan JSON, latched)")
    state_topic: str = parameter(topics.SIM_STATE_TOPIC, "the sim's state documents in (std_msgs/String)")
    cmd_vel_topic: str = parameter(topics.CMD_VEL_TOPIC, "motion commands out (geometry_msgs/Twist)")
    status_topic: str = parameter(topics.POLICY_STATUS_TOPIC, "one JSON status per decision out (latched)")
    gripper_service: str = parameter(topics.GRIPPER_SERVICE, "the sim's gripper service (std_srvs/SetBool)")
    reload_period: float = parameter(1.0, "seconds between looks at the checkpoint file's mtime", above=0.0,
                                     high=3600.0)
    answer_timeout: float = parameter(
        5.0, "seconds to wait for the sim's answer to an action before acting on the next frame", above=0.0,
        high=3600.0, live="at once")
    torch_threads: int = parameter(
        1, "intra-op threads of the MDQN (more only slow one frame down on a busy CPU)", low=1,
        high=MAX_TORCH_THREADS)
    device: str = parameter("auto", "where the encoder and the MDQN run: auto (a GPU if torch sees one), cpu, "
                                    "cuda or cuda:N; one that is not there stops the node at start")
    mode: str = parameter(
        "sim", "sim: act on camera frames paired with the sim's /sim/state documents, one action per answer, "
        "stop at the task's success or failure; camera: act on camera frames alone (a real robot, Gazebo), "
        "no task verification, stop after max_steps or at the next plan", choices=MODES)
    min_action_period: float = parameter(
        1.0, "camera mode: at least this many seconds between two actions (1.0 = one primitive: the Twists "
        "are the velocities of a 1 s primitive); sim mode paces by the sim's answers", low=0.0, high=3600.0)
    loop_guard: bool = parameter(
        False, "act through the loop guard: on a view seen before in the episode, take the best action not yet "
        "tried there (a recovery from the loops of a memoryless greedy policy; docs/learning.md)")
    camera_qos: str = parameter(
        "auto", "QoS of the camera subscription: auto (follow what the publishers offer: latched from the "
        "sim, best-effort from a camera driver or ros2 bag play), sensor_data (best-effort, volatile), "
        "reliable (volatile) or latched (reliable, transient-local)", choices=CAMERA_QOS_CHOICES)

    def __post_init__(self) -> None:
        check_bounds(self)
        for name, choices in (("mode", MODES), ("camera_qos", CAMERA_QOS_CHOICES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} {getattr(self, name)!r} is not supported; choose one of {', '.join(choices)}")

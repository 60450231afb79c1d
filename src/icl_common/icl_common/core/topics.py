"""Default names of the ROS graph's topics and services (DESIGN.md; every node can remap them).

Plain constants without rclpy, so that the rclpy-free config modules (e.g.
``icl_sim_node.core.sim_config``) and the nodes, the recorder and the CLIs take the same names from
one place. Every name is **relative**: a node resolves it in its own namespace, so
``--ros-args -r __ns:=/r1`` (or a launch namespace) moves the whole graph (``sim/state`` becomes
``/r1/sim/state``). In the root namespace they resolve to DESIGN.md's absolute names
(``sim/state`` -> ``/sim/state``). Compare a name with the graph's only after resolving it
(``Node.resolve_topic_name``, ``rclpy.expand_topic_name.expand_topic_name``).
"""
from __future__ import annotations

CAMERA_TOPIC = "camera/image_raw"
#: not in DESIGN.md: the sim's camera model, beside the image as image_transport puts it (docs/ros.md, "Frames")
CAMERA_INFO_TOPIC = "camera/camera_info"
ODOM_TOPIC = "odom"
SIM_STATE_TOPIC = "sim/state"
CMD_VEL_TOPIC = "cmd_vel"
INSTRUCTION_TOPIC = "instruction"
STAGES_TOPIC = "instruction/stages"
#: not in DESIGN.md: an addition listed in docs/ARCHITECTURE.md
INSTRUCTION_ERROR_TOPIC = "instruction/error"
POLICY_STATUS_TOPIC = "policy/status"
TRAINING_PROGRESS_TOPIC = "training/progress"
#: not in DESIGN.md: the ROS trainer's episode plans (docs/ARCHITECTURE.md); the sim listens there
#: when started with ``-p stages_topic:=training/task``
TRAINING_TASK_TOPIC = "training/task"
GRIPPER_SERVICE = "gripper"
#: not in DESIGN.md: Table I's interactions (docs/ros.md, "Interaction services"): open (true) or
#: close (false) the nearest openable (std_srvs/SetBool)
OPEN_SERVICE = "open"
#: not in DESIGN.md: switch the nearest toggleable on (true) or off (false) (std_srvs/SetBool)
TOGGLE_SERVICE = "toggle"
#: not in DESIGN.md: fill the held container at a sink that is on (std_srvs/Trigger)
FILL_SERVICE = "fill"
#: not in DESIGN.md: pour what the held object holds into the nearest empty container (std_srvs/Trigger)
POUR_SERVICE = "pour"
#: not in DESIGN.md: wash the held object at a sink that is on (std_srvs/Trigger)
WASH_SERVICE = "wash"
SIM_RESET_SERVICE = "sim/reset"

#: The topics of DESIGN.md's graph table, in its order.
DESIGN_TOPICS: tuple[str, ...] = (
    CAMERA_TOPIC, ODOM_TOPIC, SIM_STATE_TOPIC, CMD_VEL_TOPIC, INSTRUCTION_TOPIC, STAGES_TOPIC,
    POLICY_STATUS_TOPIC, TRAINING_PROGRESS_TOPIC,
)

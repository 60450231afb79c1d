"""Launch the icl-ros graph: ``ros2 launch icl_bringup icl.launch.py [name:=value ...]``.

Starts the sim, instruction and policy nodes (DESIGN.md graph) with this package's parameter files
(``config/<node>.yaml``), or the ROS-aware trainer instead of the policy (``train:=true``), and the
MCAP recorder with ``record:=run.mcap`` (a file) or ``bag:=run`` (a rosbag2 bag folder).
``ros2 launch icl_bringup icl.launch.py --show-args`` lists the arguments; docs/ros.md ("Launch") shows them at work. Arguments given on the command
line override the parameter files (``layout:=galley`` wins over the ``layout`` in ``sim_params``).
``namespace:=/r1`` moves every node and, as their topic and service names are relative, the
whole graph under ``/r1``. Discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE`` of every node) is the
environment's, LOCALHOST when it sets none; ``discovery_range:=SUBNET`` opens the graph to the
subnet (docs/security.md). A value outside an argument's choices, or a parameter file that is not
there, stops the launch with a message naming the argument before any node starts; a node that
exits (e.g. a bad value in its parameter file) ends the launch.
"""
import os

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable, Shutdown
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import EnvironmentVariable, LaunchConfiguration, NotEqualsSubstitution, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path
from icl_sim_node.core.layouts import LAYOUTS, get_layout

#: The values rcl takes for ROS_AUTOMATIC_DISCOVERY_RANGE.
DISCOVERY_RANGES = ["LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT"]
#: The severities ``--ros-args --log-level`` takes.
LOG_LEVELS = ["debug", "info", "warn", "error", "fatal"]
BOOLEANS = ["true", "false"]
#: The nodes that have a parameter file ``config/<node>.yaml`` and a ``<node>_params`` argument.
PARAMETER_FILES = ("sim", "instruction", "policy", "trainer")


def _parameter_file_argument(node: str) -> DeclareLaunchArgument:
    return DeclareLaunchArgument(
        f"{node}_params", default_value=PathJoinSubstitution([FindPackageShare("icl_bringup"), "config", f"{node}.yaml"]),
        description=f"parameter file of the {node} node")


def launch_arguments() -> list[DeclareLaunchArgument]:
    """Every argument of this launch file, with its default and the values it takes."""
    return [
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of every node and so of the graph's topics ('' = the root, /r1 ...)"),
        DeclareLaunchArgument("layout", default_value="kitchen",
                              description=f"kitchen layout of the sim (and of the trainer's worlds): "
                                          f"{', '.join(LAYOUTS)} or gen:SEED (a generated kitchen)"),
        DeclareLaunchArgument("log_level", default_value="info", choices=LOG_LEVELS,
                              description="log level of every node"),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=BOOLEANS,
                              description="use_sim_time of every node (true needs a /clock publisher)"),
        *(_parameter_file_argument(node) for node in PARAMETER_FILES),
        DeclareLaunchArgument("checkpoint", default_value=str(shipped_checkpoint_path()),
                              description="checkpoint the policy runs (default: the one shipped with icl_policy_node)"),
        DeclareLaunchArgument("train", default_value="false", choices=BOOLEANS,
                              description="run the ROS-aware trainer instead of the policy"),
        DeclareLaunchArgument("record", default_value="", description="MCAP file to record the graph's topics to ('' = none)"),
        DeclareLaunchArgument("bag", default_value="",
                              description="rosbag2 bag folder (DIR/DIR_0.mcap + metadata.yaml) to record the graph's "
                                          "topics to, as icl record --bag ('' = none)"),
        DeclareLaunchArgument(
            "discovery_range", default_value=EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"),
            choices=DISCOVERY_RANGES,
            description="ROS_AUTOMATIC_DISCOVERY_RANGE of every node (default: the environment's, else LOCALHOST)"),
    ]


def _check_arguments(context: LaunchContext) -> list:
    """Refuse, before any node starts, a ``layout`` that is no layout (``gen:SEED`` included, so it
    has no fixed choices) and a ``<node>_params`` that names no file (launch_ros would only warn and
    start the node with its defaults)."""
    try:
        get_layout(LaunchConfiguration("layout").perform(context))
    except ValueError as error:
        raise RuntimeError(f"launch argument layout: {error}") from None
    for node in PARAMETER_FILES:
        path = LaunchConfiguration(f"{node}_params").perform(context)
        if not os.path.isfile(path):
            raise RuntimeError(f"launch argument {node}_params: '{path}' is not a file")
    return []


def _node(package: str, executable: str, name: str, parameters: list, **options) -> Node:
    """A node of the graph in the launch's namespace, with its log level and use_sim_time. The graph
    needs every one of its nodes, so one that exits (a bad parameter: status 2 and the reason, the
    trainer done) ends the launch."""
    common = {"use_sim_time": LaunchConfiguration("use_sim_time")}
    return Node(package=package, executable=executable, name=name, namespace=LaunchConfiguration("namespace"),
                parameters=[*parameters, common], ros_arguments=["--log-level", LaunchConfiguration("log_level")],
                output="screen", on_exit=Shutdown(reason=f"{name} exited"), **options)


def generate_launch_description() -> LaunchDescription:
    """The graph of DESIGN.md with its launch arguments."""
    layout = {"layout": ParameterValue(LaunchConfiguration("layout"), value_type=str)}
    train = LaunchConfiguration("train")
    record, bag = LaunchConfiguration("record"), LaunchConfiguration("bag")
    return LaunchDescription([
        *launch_arguments(),
        OpaqueFunction(function=_check_arguments),
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", LaunchConfiguration("discovery_range")),
        _node("icl_sim_node", "sim_node", "icl_sim", [LaunchConfiguration("sim_params"), layout]),
        _node("icl_instruction_node", "instruction_node", "icl_instruction", [LaunchConfiguration("instruction_params")]),
        _node("icl_policy_node", "policy_node", "icl_policy",
              [LaunchConfiguration("policy_params"), {"checkpoint": LaunchConfiguration("checkpoint")}],
              condition=UnlessCondition(train)),
        _node("icl_policy_node", "trainer", "icl_trainer", [LaunchConfiguration("trainer_params"), layout],
              condition=IfCondition(train)),
        _node("icl_bringup", "record", "icl_recorder", [], arguments=["-o", record],
              condition=IfCondition(NotEqualsSubstitution(record, ""))),
        _node("icl_bringup", "record", "icl_bag_recorder", [], arguments=["--bag", bag],
              condition=IfCondition(NotEqualsSubstitution(bag, ""))),
    ])

"""Launch the icl-ros graph on a real ROS 2 Jazzy install (``ros2 launch icl_bringup icl.launch.py``).

Starts the sim, instruction and policy nodes (DESIGN.md graph), optionally the ROS-aware trainer
(``train:=true``) and the MCAP recorder (``record:=run.mcap``). The sim node reads
``config/sim.yaml`` of this package unless ``sim_params:=...`` names another file. Discovery stays
on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless ``discovery_range:=SUBNET`` opens
the graph to the subnet (docs/security.md).
Needs ``launch`` and ``launch_ros``, which the development venv cannot install, so this file is
only compiled and inspected by the tests there.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """The graph of DESIGN.md with its launch arguments."""
    sim_params = LaunchConfiguration("sim_params")
    checkpoint = LaunchConfiguration("checkpoint")
    record = LaunchConfiguration("record")
    train = LaunchConfiguration("train")
    return LaunchDescription([
        DeclareLaunchArgument(
            "sim_params",
            default_value=PathJoinSubstitution([FindPackageShare("icl_bringup"), "config", "sim.yaml"]),
            description="parameter file of the sim node",
        ),
        DeclareLaunchArgument("checkpoint", default_value="", description="policy checkpoint (policy node parameter)"),
        DeclareLaunchArgument("train", default_value="false", description="run the ROS-aware trainer instead of the policy"),
        DeclareLaunchArgument("record", default_value="", description="MCAP file to record the graph's topics to"),
        DeclareLaunchArgument("discovery_range", default_value="LOCALHOST",
                              description="ROS_AUTOMATIC_DISCOVERY_RANGE of every node: LOCALHOST, SUBNET or OFF"),
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", LaunchConfiguration("discovery_range")),
        Node(package="icl_sim_node", executable="sim_node", name="icl_sim", parameters=[sim_params], output="screen"),
        Node(package="icl_instruction_node", executable="instruction_node", name="icl_instruction", output="screen"),
        Node(
            package="icl_policy_node", executable="policy_node", name="icl_policy",
            parameters=[{"checkpoint": checkpoint}], condition=UnlessCondition(train), output="screen",
        ),
        Node(package="icl_policy_node", executable="trainer", name="icl_trainer", condition=IfCondition(train), output="screen"),
        Node(
            package="icl_bringup", executable="record", name="icl_recorder", arguments=["-o", record],
            condition=IfCondition(PythonExpression(["'", record, "' != ''"])), output="screen",
        ),
    ])

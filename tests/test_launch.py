"""The launch file and its parameter files: every default is one its node takes, every argument does
what docs/ros.md ("Launch") says, a bad value is refused by name.

The parameter-file checks need no ROS. The others load the installed launch file (a colcon build
of ros_ws/ per session, tests/test_colcon_build.py) with ``launch`` or run ``ros2 launch`` as a
user types it; they skip where ``launch``/the ``ros2`` CLI are not installed.
"""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Callable

import pytest
import yaml

from icl_common.core import topics
from icl_instruction_node.ros.instruction_node import InstructionNodeConfig
from icl_policy_node.core.policy_config import PolicyNodeConfig
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.ros.trainer_node import TrainerNodeConfig
from icl_sim_node.core.sim_config import SimNodeConfig
from test_colcon_build import PARAMETER_FILES, ROOT, colcon_install, echo_once, launched, ros2, sourced_environment, until

CONFIG = ROOT / "src" / "icl_bringup" / "config"
ROS_MD = ROOT / "docs" / "ros.md"
#: The config classes whose fields each parameter file sets (the trainer node declares two).
NODE_CONFIGS: dict[str, tuple[type, ...]] = {
    "sim": (SimNodeConfig,), "instruction": (InstructionNodeConfig,), "policy": (PolicyNodeConfig,),
    "trainer": (TrainerNodeConfig, TrainConfig),
}


def _defaults(config_classes: tuple[type, ...]) -> dict:
    """The ROS parameters the classes' defaults give, as YAML holds them (tuples as lists)."""
    merged: dict = {}
    for config_class in config_classes:
        merged.update(json.loads(json.dumps(dataclasses.asdict(config_class()))))
    return merged


@pytest.mark.parametrize("node", PARAMETER_FILES)
def test_parameter_file_holds_exactly_the_nodes_defaults_for_any_name(node: str) -> None:
    document = yaml.safe_load((CONFIG / f"{node}.yaml").read_text())
    assert list(document) == ["/**"], "the `/**` key applies the file under any node name and namespace"
    assert document["/**"]["ros__parameters"] == _defaults(NODE_CONFIGS[node])


def test_parameter_files_name_topics_relative_so_a_namespace_moves_them() -> None:
    for node in PARAMETER_FILES:
        parameters = yaml.safe_load((CONFIG / f"{node}.yaml").read_text())["/**"]["ros__parameters"]
        names = {key: value for key, value in parameters.items()
                 if key.endswith(("_topic", "_service")) and isinstance(value, str)}
        assert names and all(not value.startswith("/") for value in names.values()), (node, names)


# --- the launch description (needs `launch`) ----------------------------------------------------
@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's colcon install of ros_ws/."""
    return colcon_install(tmp_path_factory)


@pytest.fixture
def arguments(install: Path, monkeypatch: pytest.MonkeyPatch) -> dict:
    """Name -> DeclareLaunchArgument of the installed launch file, with the install on the ament index."""
    pytest.importorskip("launch_ros", reason="launch_ros is not installed (../shared/ros2-tools/install.sh .venv)")
    from launch.launch_description_sources import get_launch_description_from_python_launch_file

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(install / "icl_bringup"))
    description = get_launch_description_from_python_launch_file(
        str(install / "icl_bringup" / "share" / "icl_bringup" / "launch" / "icl.launch.py"))
    return {argument.name: argument for argument in description.get_launch_arguments()}


def _default(argument) -> str:
    from launch import LaunchContext
    from launch.utilities import perform_substitutions

    return perform_substitutions(LaunchContext(), argument.default_value)


def _rclpy_takes(namespace: str = "", log_level: str = "info", use_sim_time: str = "false") -> None:
    """rclpy builds a node in ``namespace`` with ``--log-level log_level`` and ``use_sim_time``,
    as launch_ros passes them."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    context = Context()
    rclpy.init(context=context, args=["probe", "--ros-args", "--log-level", log_level, "-p",
                                      f"use_sim_time:={use_sim_time}"])
    try:
        node = Node("probe", namespace=namespace, context=context)
        assert node.get_parameter("use_sim_time").value is yaml.safe_load(use_sim_time)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def _parameter_file(node: str) -> Callable[[str], None]:
    def check(path: str) -> None:
        assert Path(path).read_text() == (CONFIG / f"{node}.yaml").read_text(), f"{path} is not config/{node}.yaml"
    return check


def _checkpoint(path: str) -> None:
    from icl_policy_node.core.checkpoint import load_checkpoint

    assert load_checkpoint(path).config is not None


def _condition_is_false(value: str) -> None:
    from launch import LaunchContext
    from launch.conditions import IfCondition

    assert IfCondition(value).evaluate(LaunchContext()) is False


def _layout(value: str) -> None:
    from icl_sim_node.core.layouts import get_layout

    get_layout(value)
    assert SimNodeConfig(layout=value).layout == TrainConfig().replace(**{"task.layout": value}).task.layout == value


def _discovery_range(value: str) -> None:
    from icl_common.ros.nodes import domain_exposure

    assert domain_exposure({"ROS_AUTOMATIC_DISCOVERY_RANGE": value}) is None, "the default must not open the domain"


#: How each argument's default is checked against what takes it.
DEFAULT_CHECKS: dict[str, Callable[[str], None]] = {
    "namespace": lambda value: _rclpy_takes(namespace=value),
    "layout": _layout,
    "log_level": lambda value: _rclpy_takes(log_level=value),
    "use_sim_time": lambda value: _rclpy_takes(use_sim_time=value),
    **{f"{node}_params": _parameter_file(node) for node in PARAMETER_FILES},
    "checkpoint": _checkpoint,
    "train": _condition_is_false,
    "record": lambda value: _condition_is_false(str(value != "").lower()),
    "bag": lambda value: _condition_is_false(str(value != "").lower()),
    "discovery_range": _discovery_range,
}


@pytest.mark.slow
def test_every_arguments_default_is_a_value_its_node_takes(arguments: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    assert set(arguments) == set(DEFAULT_CHECKS), "an argument without a check of its default, or the reverse"
    for name, argument in arguments.items():
        default = _default(argument)
        assert argument.choices is None or default in argument.choices, (name, default)
        DEFAULT_CHECKS[name](default)


@pytest.mark.slow
@pytest.mark.parametrize(("environment", "expected"), [(None, "LOCALHOST"), ("SUBNET", "SUBNET"), ("OFF", "OFF")])
def test_discovery_range_defaults_to_the_environments(arguments: dict, monkeypatch: pytest.MonkeyPatch,
                                                      environment: str | None, expected: str) -> None:
    if environment is None:
        monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    else:
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", environment)
    assert _default(arguments["discovery_range"]) == expected


@pytest.mark.slow
def test_every_argument_is_documented(arguments: dict) -> None:
    section = ROS_MD.read_text().split("## Launch\n", 1)[1].split("\n## ", 1)[0]
    assert not [name for name in arguments if f"`{name}`" not in section]


# --- ros2 launch --------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize(("argument", "named"), [
    ("layout:=moon", r"launch argument layout: unknown layout 'moon'; known: kitchen"),
    ("layout:=gen:9-3", r"launch argument layout: .*gen:9-3"),
    ("log_level:=loud", r'Argument "log_level" provided value "loud" is not valid'),
    ("train:=maybe", r'Argument "train" provided value "maybe" is not valid'),
    ("sim_params:=/no/such/sim.yaml", r"launch argument sim_params: '/no/such/sim.yaml' is not a file"),
    ("namespace:=r 1", r"Invalid namespace"),
])
def test_a_bad_argument_stops_the_launch_naming_it(install: Path, ros_domain: int, argument: str, named: str) -> None:
    environment = sourced_environment(install, ros_domain)
    result = ros2(environment, "launch", "icl_bringup", "icl.launch.py", argument, timeout=60)
    assert result.returncode != 0 and re.search(named, result.stdout + result.stderr), result.stdout + result.stderr
    assert "process started" not in result.stdout + result.stderr, "no node may start"


@pytest.mark.slow
def test_a_bad_value_in_a_parameter_file_ends_the_launch_naming_it(install: Path, ros_domain: int,
                                                                   tmp_path: Path) -> None:
    sim_params = tmp_path / "sim.yaml"
    sim_params.write_text((CONFIG / "sim.yaml").read_text().replace("motion_mode: discrete", "motion_mode: teleport"))
    environment = sourced_environment(install, ros_domain)
    result = ros2(environment, "launch", "icl_bringup", "icl.launch.py", f"sim_params:={sim_params}", timeout=120)
    output = result.stdout + result.stderr
    assert "sim_node: motion_mode 'teleport' is not supported" in output and "exit code 2" in output, output[-3000:]
    assert "was required: shutting down launched system" in output, "the graph stops without its sim"


@pytest.mark.slow
def test_a_bad_discovery_range_in_the_environment_is_refused(install: Path, ros_domain: int) -> None:
    environment = dict(sourced_environment(install, ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="WIDE")
    result = ros2(environment, "launch", "icl_bringup", "icl.launch.py", timeout=60)
    assert result.returncode != 0 and 'Argument "discovery_range" provided value "WIDE"' in result.stdout + result.stderr


@pytest.mark.slow
@pytest.mark.ros
def test_namespace_layout_log_level_record_and_sim_params_apply_to_the_whole_graph(install: Path, ros_domain: int,
                                                                       tmp_path: Path) -> None:
    from mcap.reader import make_reader

    environment = sourced_environment(install, ros_domain)
    recording, bag, sim_params = tmp_path / "run.mcap", tmp_path / "bag", tmp_path / "sim.yaml"
    sim_params.write_text((CONFIG / "sim.yaml").read_text().replace("image_size: 128", "image_size: 48"))
    expected = {f"/r1/{name.lstrip('/')}" for name in topics.DESIGN_TOPICS} - {"/r1/training/progress"}
    with launched(environment, "namespace:=/r1", "layout:=tiny", "log_level:=warn", f"record:={recording}",
                  f"bag:={bag}", f"sim_params:={sim_params}") as launch:
        listed = until(lambda: ros2(environment, "topic", "list", "--no-daemon", "--spin-time", "3").stdout,
                        lambda out: expected <= set(out.split()), 60, f"the topics {sorted(expected)}")
        assert not {f"/{name.lstrip('/')}" for name in topics.DESIGN_TOPICS} & set(listed.split()), listed
        assert echo_once(environment, "/r1/sim/state")["ground_truth"]["layout"] == "tiny"
        height = ros2(environment, "topic", "echo", "--once", "--no-daemon", "--no-lost-messages", "--field", "height",
                      "--qos-durability", "transient_local", "--qos-reliability", "reliable", "/r1/camera/image_raw",
                      "sensor_msgs/msg/Image", timeout=60)
        assert height.stdout.split()[:1] == ["48"], "sim_params' `/**` applies in the namespace: " + height.stdout
        reset = ros2(environment, "service", "call", "/r1/sim/reset", "std_srvs/srv/Trigger", timeout=60)
        assert "success=True" in reset.stdout, reset.stdout + reset.stderr
        until(lambda: str(recording.stat().st_size if recording.exists() else 0), lambda size: int(size) > 0, 30,
               "the recording to start")
    log = launch.log_path.read_text()
    assert "process started" in log and "config:" not in log, "log_level:=warn keeps the nodes' INFO lines out"
    with recording.open("rb") as stream:
        recorded = {channel.topic for channel in make_reader(stream).get_summary().channels.values()}
    assert "/r1/sim/state" in recorded and "/sim/state" not in recorded, recorded
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:  # the bag recorder's metadata.yaml, written at the launch's clean stop
        assert "/r1/sim/state" in {connection.topic for connection in reader.connections}

"""``ros2 param`` against a running sim node, as a user types it (docs/ros.md, "Parameters")."""
from __future__ import annotations

import os
import subprocess

import pytest

from icl_common.core.processes import ros_environment
from ros_harness import VENV_BIN, NodeProcess

ROS2 = VENV_BIN / "ros2"
pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not ROS2.exists(), reason=f"{ROS2} is absent (make installs it from ../shared/ros2-tools)")]


def ros2_param(domain: int, *args: str) -> subprocess.CompletedProcess:
    """``ros2 param VERB /icl_sim ...`` without the daemon, waiting up to 20 s for the node."""
    env = {**ros_environment(domain), "PATH": f"{VENV_BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    verb, *rest = args
    return subprocess.run([str(ROS2), "param", verb, "--no-daemon", "--timeout", "20", "/icl_sim", *rest],
                          env=env, capture_output=True, text=True, timeout=90)


def test_ros2_param_describes_refuses_and_sets_the_sim_parameters(ros_domain: int) -> None:
    with NodeProcess("sim_node", ros_domain, ["--ros-args", "-p", "image_size:=32"]) as sim:
        described = ros2_param(ros_domain, "describe", "image_size", "seed")
        assert described.returncode == 0, described.stderr
        assert ("Parameter name: image_size\n  Type: integer\n  Description: side of the square rgb8 camera frame, "
                "pixels\n  Constraints:\n    Read only: true\n    Min value: 16\n    Max value: 1024\n") in described.stdout
        assert "Additional constraints: may be set while the node runs; takes effect at the next /sim/reset" in (
            described.stdout)

        refused = ros2_param(ros_domain, "set", "image_size", "-5")
        assert "Setting parameter failed: Trying to set a read-only parameter: image_size." in refused.stderr
        out_of_range = ros2_param(ros_domain, "set", "task_stage", "-9")
        assert "Setting parameter failed: Parameter task_stage out of range. Min: -1" in out_of_range.stderr
        beyond_every_plan = ros2_param(ros_domain, "set", "task_stage", "17")
        assert ("Setting parameter failed: Parameter task_stage out of range. Min: -1, Max: 15, value: 17"
                in beyond_every_plan.stderr)
        too_fast = ros2_param(ros_domain, "set", "max_angular_speed", "1.0e+300")
        assert ("Setting parameter failed: Parameter max_angular_speed out of range Min: 0.0, Max: 6.283185307179586"
                in too_fast.stderr)
        bad_choice = ros2_param(ros_domain, "set", "reward.scaling", "nope")
        assert "Setting parameter failed: unknown reward scaling 'nope'" in bad_choice.stderr

        accepted = ros2_param(ros_domain, "set", "seed", "5")
        assert accepted.stdout == "Set parameter successful: seed takes effect at the next /sim/reset\n", accepted.stderr
        assert "Integer value is: 5" in ros2_param(ros_domain, "get", "seed").stdout
        assert sim.alive(), sim.log()

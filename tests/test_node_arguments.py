"""The command line of every node executable (``run_node``): ``--help`` prints help and starts
nothing; a parameter of the wrong type is one line naming it and exit status 2, never a traceback."""
from __future__ import annotations

import importlib
import subprocess
from typing import Callable

import pytest

from icl_common.core.processes import ros_environment
from ros_harness import VENV_BIN

pytestmark = pytest.mark.ros

#: console script -> its ``main``
EXECUTABLES = {"sim_node": "icl_sim_node.ros.sim_node", "instruction_node": "icl_instruction_node.ros.instruction_node",
               "policy_node": "icl_policy_node.ros.policy_node", "trainer": "icl_policy_node.ros.trainer_node"}
#: (console script, parameter, what the one line must say)
BAD_TYPES = [
    ("sim_node", "seed:=1.5", "'seed' to '1.5' of type 'DOUBLE', expecting type 'INTEGER'"),
    ("sim_node", "reward.stage_rewards:=abc",
     "'reward.stage_rewards' to 'abc' of type 'STRING', expecting type 'DOUBLE_ARRAY'"),
    ("instruction_node", "error_topic:=[1, 2]",
     "'error_topic' to '[1, 2]' of type 'INTEGER_ARRAY', expecting type 'STRING'"),
    ("policy_node", "max_steps:=abc", "'max_steps' to 'abc' of type 'STRING', expecting type 'INTEGER'"),
    ("policy_node", "stage:=1.5", "'stage' to '1.5' of type 'DOUBLE', expecting type 'INTEGER'"),
    ("policy_node", "loop_guard:=sometimes", "'loop_guard' to 'sometimes' of type 'STRING', expecting type 'BOOL'"),
    ("trainer", "exploration.guide_fraction:=some",
     "'exploration.guide_fraction' to 'some' of type 'STRING', expecting type 'DOUBLE'"),
    ("trainer", "curriculum.stage_episodes:=abc",
     "'curriculum.stage_episodes' to 'abc' of type 'STRING', expecting type 'INTEGER'"),
    ("trainer", "task.objects:=5", "'task.objects' to '5' of type 'INTEGER', expecting type 'STRING_ARRAY'"),
]


def _main(script: str) -> Callable[[list[str]], int]:
    return importlib.import_module(EXECUTABLES[script]).main


@pytest.mark.parametrize("script", list(EXECUTABLES))
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_prints_usage_and_starts_nothing(script: str, flag: str, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    import rclpy

    def started(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"{script} {flag} initialised rclpy")

    monkeypatch.setattr(rclpy, "init", started)
    assert _main(script)([flag]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {script} [--ros-args [-p NAME:=VALUE ...]")
    assert "-r __ns:=/r1 moves them all under /r1" in out


@pytest.mark.parametrize(("script", "parameter", "named"), BAD_TYPES)
def test_a_parameter_of_the_wrong_type_is_one_line_and_status_2(script: str, parameter: str, named: str,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert _main(script)(["--ros-args", "--log-level", "fatal", "-p", parameter]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [err.strip()] and err.startswith(f"{script}: Trying to set parameter {named}"), err


@pytest.mark.slow  # imports torch: a few seconds
def test_the_policy_node_executable_reports_a_bad_parameter_without_a_traceback(ros_domain: int) -> None:
    result = subprocess.run([str(VENV_BIN / "policy_node"), "--ros-args", "-p", "max_steps:=abc"],
                            env=ros_environment(ros_domain), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "policy_node: Trying to set parameter 'max_steps'" in result.stderr


@pytest.mark.parametrize("parameter", ["stage_episodes:=50", "curriculum.stage_episode:=50"])
def test_the_trainer_refuses_a_parameter_it_does_not_have_instead_of_training_the_defaults(
        parameter: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert _main("trainer")(["--ros-args", "--log-level", "fatal", "-p", parameter]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [err.strip()] and f"unknown parameter(s) '{parameter.split(':=')[0]}'" in err, err

"""The README's examples, run as a user types them.

Each test names the exact line it runs and first checks that README.md still shows it, so the
README and these tests cannot drift apart. Every command is a subprocess of the venv's ``icl``
(or the ``ros2`` CLI); ROS ones run on a ROS domain of the test's own and stop every process they
start. Examples too costly for the suite (training) are documented checks in docs/CONTRIBUTING.md.
"""
from __future__ import annotations

import json
import re
import shlex
import subprocess
from pathlib import Path
from typing import Iterator

import pytest

from icl_common.core.processes import VENV_BIN, ros_environment, stop_process
from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import Plan
from ros_harness import NodeProcess

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PAPER_MODEL = "src/icl_policy_node/models/icl_paper_kitchen.pt"
GENERALIST = ROOT / "src/icl_policy_node/models/icl_generalist.pt"


def shown(line: str) -> str:
    """``line``, after checking that the README shows it verbatim."""
    assert line in README, f"README.md no longer shows: {line}"
    return line


def icl(line: str, *extra: str, timeout: float = 300, env: dict[str, str] | None = None,
        cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    """Run the README's ``icl ...`` line (plus ``extra`` arguments) with the venv's icl."""
    argv = shlex.split(shown(line))
    assert argv[0] == "icl", line
    return subprocess.run([str(VENV_BIN / "icl"), *argv[1:], *extra], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def succeeded(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result.stdout


def test_the_two_commands_open_the_readme() -> None:
    first_block = README.split("```")[1]
    assert "make demo" in first_block and "make test" in first_block


def test_parse_prints_the_four_cumulative_stages_of_a_paraphrase() -> None:
    out = succeeded(icl('icl parse --stages "Locate the loaf, grab it and then head to the refrigerator, then put it inside"'))
    assert out.splitlines() == ["find the bread", "find the bread, take it", "find the bread, take it, go to the fridge",
                                "find the bread, take it, go to the fridge, and place the bread inside"]


def test_the_gymnasium_line_makes_the_env() -> None:
    line = shown("""python -c 'import gymnasium; print(gymnasium.make("icl_sim_node:ICLKitchen-v0").action_space)'""")
    argv = shlex.split(line)
    result = subprocess.run([str(VENV_BIN / "python"), *argv[1:]], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert re.search(r"Discrete\(\d+\)", succeeded(result))


def test_bench_list_names_every_benchmark() -> None:
    assert set(succeeded(icl("icl bench --list")).split()) >= {"env", "latency", "mcap", "train"}


@pytest.mark.slow
def test_evaluate_the_paper_model_on_the_bread() -> None:
    out = succeeded(icl(f"icl evaluate {PAPER_MODEL} --objects bread --episodes 20"))
    assert "bread" in out and re.search(r"success", out)


@pytest.mark.slow
def test_every_start_plays_the_517_held_out_starts_and_most_succeed(tmp_path: Path) -> None:
    report = tmp_path / "every_start.json"
    succeeded(icl(f"icl evaluate {PAPER_MODEL} --every-start", "--json", str(report)))
    result = json.loads(report.read_text())
    assert result["episodes"] == 517
    assert result["success_rate"] >= 0.9  # the README's "What ships now": the shipped seed scores 0.975


@pytest.mark.slow
def test_the_oracle_solves_three_generated_kitchens(tmp_path: Path) -> None:
    out = succeeded(icl("icl oracle-demo --layouts gen:0-2", "--out", str(tmp_path)))
    assert out.count("success in") == 3, out
    assert sorted(path.name for path in tmp_path.glob("*.png")) == [f"oracle_gen_{k}.png" for k in range(3)]


@pytest.mark.ros
def test_instruct_prints_the_plan_of_a_running_instruction_node(ros_domain: int) -> None:
    with NodeProcess("instruction_node", ros_domain) as node:
        result = icl('icl instruct "find the bread, take it"', env=ros_environment(ros_domain), timeout=60)
        assert result.returncode == 0, result.stderr + node.log()
    assert Plan.from_json(result.stdout) == parse_instruction("find the bread, take it")


def demo(line: str, ros_domain: int, out: Path) -> str:
    """The README's demo line on the test's own domain and output folder; its stdout after a success."""
    result = icl(line, "--domain-id", str(ros_domain), "--out", str(out), timeout=280)
    out_text = succeeded(result)
    assert "result: success" in out_text
    assert (out / "run.mcap").is_file() and (out / "run.png").is_file()
    return out_text


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_make_demo_s_command_succeeds_through_the_four_stages(ros_domain: int, tmp_path: Path) -> None:
    shown("`make demo` (= `icl demo`)")
    out = demo("icl demo", ros_domain, tmp_path)
    assert re.findall(r"stage (\d) done after", out) == ["1", "2", "3", "4"]


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_demo_runs_another_instruction_of_the_paper_model_s_set(ros_domain: int, tmp_path: Path) -> None:
    out = demo('icl demo --instruction "find the bread, take it"', ros_domain, tmp_path)
    assert re.findall(r"stage (\d) done after", out) == ["1", "2"]


@pytest.mark.skipif(not GENERALIST.is_file(), reason=f"the shipped generalist {GENERALIST} is not there")
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_generalist_solves_the_held_out_start_the_known_limits_name(ros_domain: int, tmp_path: Path) -> None:
    out = demo("icl demo --layout gen:1000 --seed 2", ros_domain, tmp_path)
    assert "loop guard on" in out


@pytest.fixture
def workspace_shell(tmp_path_factory: pytest.TempPathFactory, ros_domain: int) -> dict[str, str]:
    """The environment after the README's setup lines for ``ros2 run`` (a colcon build of ros_ws,
    its setup.sh sourced, the venv on AMENT_PREFIX_PATH), on the test's domain. Skips without the
    ros2 CLI (../shared/ros2-tools)."""
    from test_colcon_build import colcon_install, ros2_cli, sourced_environment

    for line in ("make colcon", ". ros_ws/install/setup.sh", "export AMENT_PREFIX_PATH=$AMENT_PREFIX_PATH:$PWD/.venv"):
        shown(line)
    ros2_cli()
    return sourced_environment(colcon_install(tmp_path_factory), ros_domain)


@pytest.fixture
def ros2_run_instruction_node(workspace_shell: dict[str, str], tmp_path: Path) -> Iterator[subprocess.Popen]:
    line = shown("ros2 run icl_instruction_node instruction_node")
    log = open(tmp_path / "ros2-run.log", "w+")
    process = subprocess.Popen([str(VENV_BIN / "ros2"), *shlex.split(line)[1:]], env=workspace_shell, stdout=log,
                               stderr=subprocess.STDOUT, start_new_session=True)
    try:
        yield process
    finally:
        stop_process(process)
        log.close()
        subprocess.run([str(VENV_BIN / "ros2"), "daemon", "stop"], env=workspace_shell, capture_output=True, timeout=60)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ros2_run_after_the_setup_lines_answers_an_instruction(workspace_shell: dict[str, str],
                                                               ros2_run_instruction_node: subprocess.Popen) -> None:
    answered = icl('icl instruct "find the bread, take it"', env=workspace_shell, timeout=60)
    assert answered.returncode == 0, answered.stderr
    assert Plan.from_json(answered.stdout) == parse_instruction("find the bread, take it")
    pub = shlex.split(shown("""ros2 topic pub --once -w 1 --keep-alive 2 /instruction std_msgs/msg/String "{data: 'find the bread'}\""""))
    published = subprocess.run([str(VENV_BIN / "ros2"), *pub[1:]], env=workspace_shell, capture_output=True, text=True,
                               timeout=60)
    assert published.returncode == 0, published.stdout + published.stderr
    assert ros2_run_instruction_node.poll() is None, "the node ros2 run started is still running"

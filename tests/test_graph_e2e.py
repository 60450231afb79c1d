"""End to end: instruction -> plan -> policy -> sim on the paper's example, and the ``icl demo`` runner.

The success tests use the shipped checkpoint (``src/icl_policy_node/models/icl_paper_kitchen.pt``);
they are skipped only while that file does not exist. They start the sim from the first seed of
0..9 whose start pose the policy solves in process, and require the graph to take exactly the
steps of that in-process rollout. The demo's signal handling is tested
with the seconds-long training run of :mod:`policy_fixtures` (any checkpoint will do there).
"""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from std_msgs.msg import String

from icl_bringup.ros import graph_demo
from icl_bringup.ros.mcap_io import iter_records
from icl_common.core import topics
from icl_common.core.processes import ros_environment, stop_process
from icl_common.ros.nodes import COMMAND_QOS
from icl_policy_node.core.checkpoint import load_checkpoint
from icl_policy_node.ros.shipped_checkpoint import GENERALIST_CHECKPOINT, shipped_checkpoint_path
from icl_instruction_node.core.parser import PAPER_INSTRUCTION, PAPER_PLAN
from icl_sim_node.core.sim_state import TaskStatus
from policy_fixtures import greedy_rollout, last_status, ros_args, start_graph, states_of
from ros_harness import NodeProcess, resolved, wait_for_subscribers

pytestmark = pytest.mark.ros
SHIPPED = shipped_checkpoint_path()
needs_shipped = pytest.mark.skipif(not SHIPPED.is_file(), reason=f"the shipped checkpoint {SHIPPED} is not there yet")
#: Sim seeds (start poses) tried, in order, for the first one the shipped policy solves in process.
SEEDS = range(10)
GENERALIST = shipped_checkpoint_path(GENERALIST_CHECKPOINT)
#: (held-out kitchen, sim seed) pairs tried, in order, for the first one the generalist solves in process.
GENERALIST_STARTS = tuple((f"gen:{layout}", seed) for layout in range(1000, 1010) for seed in range(5))


@pytest.fixture(scope="module")
def solved_start() -> tuple[int, int]:
    """(seed, steps): the first sim seed whose start pose the shipped policy solves in process."""
    for seed in SEEDS:
        steps = greedy_rollout(SHIPPED, seed, PAPER_INSTRUCTION)
        if steps is not None:
            return seed, steps
    pytest.fail(f"the shipped checkpoint solves the paper's example from none of the sim seeds {list(SEEDS)}")


def demo_command(out: Path, domain_id: int, *args: str) -> list[str]:
    """argv of the graph demo in this venv."""
    return [sys.executable, "-m", "icl_bringup.ros.graph_demo", "--out", str(out), "--domain-id", str(domain_id), *args]


@needs_shipped
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_paper_instruction_succeeds_through_instruction_policy_and_sim_nodes(ros_domain, ros_client, solved_start):
    seed, in_process_steps = solved_start
    trained = load_checkpoint(SHIPPED).config
    sim_args = ros_args(seed=seed, layout=trained.task.layout, image_size=trained.task.image_size)
    with NodeProcess("sim_node", ros_domain, sim_args), NodeProcess("instruction_node", ros_domain), \
            NodeProcess("policy_node", ros_domain) as policy:  # default checkpoint: the shipped one
        received, _ = start_graph(ros_client)
        instruction = ros_client.node.create_publisher(String, topics.INSTRUCTION_TOPIC, COMMAND_QOS)
        ros_client.spin_until(lambda: last_status(received).get("checkpoint_loads") == 1, 90,
                              "the policy to load the shipped checkpoint")
        wait_for_subscribers(ros_client, instruction)
        instruction.publish(String(data=PAPER_INSTRUCTION))

        def task() -> TaskStatus | None:
            tasks = [s.task for s in states_of(received["states"]) if s.task is not None]
            return tasks[-1] if tasks else None

        ros_client.spin_until(lambda: task() is not None and task().done, 120, "the task to end")
        ros_client.spin_until(lambda: last_status(received).get("done"), 10, "the policy to stop")
        assert task().plan == PAPER_PLAN and task().success and task().subtask_index == 4, task()
        status = last_status(received)
        assert status["reason"] == "success", status
        assert status["step"] == in_process_steps, "the graph takes the very steps of the in-process rollout"
        assert policy.alive()


@needs_shipped
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_demo_prints_each_stage_and_saves_the_recording_and_pictures(ros_domain, tmp_path, solved_start):
    seed, in_process_steps = solved_start
    result = subprocess.run(demo_command(tmp_path, ros_domain, "--seed", str(seed)), capture_output=True, text=True,
                            timeout=220)
    assert_demo_succeeded_as_in_process(result, in_process_steps, tmp_path)
    assert f"checkpoint {SHIPPED};" in result.stdout and "loop guard off" in result.stdout


def assert_demo_succeeded_as_in_process(result: subprocess.CompletedProcess, in_process_steps: int, out: Path) -> None:
    """The demo succeeded through all four stages in exactly the in-process steps, and saved its
    recording and pictures in ``out``."""
    assert result.returncode == 0, result.stdout + result.stderr
    stages = re.findall(r"stage (\d) done after +(\d+) steps", result.stdout)
    assert [int(k) for k, _ in stages] == [1, 2, 3, 4]
    assert [int(n) for _, n in stages] == sorted(int(n) for _, n in stages)
    steps, oracle = map(int, re.search(r"(\d+) steps, oracle shortest path (\d+)", result.stdout).groups())
    assert oracle <= steps == in_process_steps
    recorded = Counter(record.topic for record in iter_records(out / "run.mcap"))
    assert recorded[resolved(topics.CMD_VEL_TOPIC)] > 0 and recorded[resolved(topics.CAMERA_TOPIC)] >= steps
    assert recorded[resolved(topics.STAGES_TOPIC)] == 1
    for picture in ("run.png", "oracle.png"):
        assert (out / picture).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def generalist_solved_start() -> tuple[str, int, int]:
    """(layout, seed, steps): the first held-out kitchen and sim seed whose start pose the shipped
    generalist solves in process with the loop guard."""
    for layout, seed in GENERALIST_STARTS:
        steps = greedy_rollout(GENERALIST, seed, PAPER_INSTRUCTION, layout=layout, loop_guard=True)
        if steps is not None:
            return layout, seed, steps
    pytest.fail(f"the shipped generalist solves the paper's example from none of {GENERALIST_STARTS}")


@pytest.mark.skipif(not GENERALIST.is_file(), reason=f"the shipped generalist {GENERALIST} is not there yet")
@pytest.mark.slow
@pytest.mark.timeout(420)
def test_demo_in_a_generated_kitchen_runs_the_generalist_with_its_loop_guard(ros_domain, tmp_path,
                                                                            generalist_solved_start):
    assert load_checkpoint(GENERALIST).config.checks.loop_guard  # it was checked, and kept, as a guarded policy
    layout, seed, in_process_steps = generalist_solved_start
    result = subprocess.run(demo_command(tmp_path, ros_domain, "--layout", layout, "--seed", str(seed)),
                            capture_output=True, text=True, timeout=220)
    assert f"checkpoint {GENERALIST}; layout {layout}; loop guard on" in result.stdout, result.stdout
    assert_demo_succeeded_as_in_process(result, in_process_steps, tmp_path)


@pytest.mark.parametrize("layout, shipped", [(None, "icl_paper_kitchen.pt"), ("kitchen", "icl_paper_kitchen.pt"),
                                             ("gen:1000", "icl_generalist.pt"), ("galley", "icl_generalist.pt")])
def test_the_demo_s_default_model_is_the_paper_s_in_its_kitchen_and_the_generalist_elsewhere(layout, shipped):
    assert graph_demo.default_checkpoint(layout) == shipped_checkpoint_path(shipped)


def children_of(pid: int) -> set[int]:
    """Pids whose parent is ``pid`` (from /proc)."""
    children = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                children.add(int(entry.name))
    return children


@pytest.mark.slow  # tiny_checkpoint trains
def test_demo_stops_every_node_it_started_when_terminated(ros_domain, tmp_path, tiny_checkpoint):
    demo = subprocess.Popen(demo_command(tmp_path, ros_domain, "--checkpoint", str(tiny_checkpoint),
                                         "--max-steps", "100000", "--timeout", "120"),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=ros_environment(ros_domain), start_new_session=True)
    try:
        lines = []
        deadline = time.monotonic() + 120
        while not any(line.startswith("plan:") for line in lines) and time.monotonic() < deadline:
            lines.append(demo.stdout.readline())
        nodes = children_of(demo.pid)
        assert len(nodes) == 4, f"recorder, sim, instruction and policy; output: {''.join(lines)}"
        demo.send_signal(signal.SIGTERM)
        assert demo.wait(60) == 130, demo.stdout.read()
        assert not [pid for pid in nodes if Path(f"/proc/{pid}").exists()], "a node outlived the demo"
    finally:
        stop_process(demo)


def test_demo_rejects_a_missing_checkpoint_with_status_2(tmp_path):
    result = subprocess.run(demo_command(tmp_path, 1, "--checkpoint", str(tmp_path / "none.pt")),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "does not exist" in result.stderr


@pytest.mark.parametrize("layout, named", [("gen:abc", "gen:abc"), ("gen:9-3", "gen:9-3"), ("nowhere", "nowhere")])
def test_demo_rejects_a_bad_layout_with_status_2_naming_it(tmp_path, layout, named):
    result = subprocess.run(demo_command(tmp_path, 1, "--layout", layout), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--layout" in result.stderr and named in result.stderr, result.stderr


@pytest.mark.parametrize("flag", ["--loop-guard=yes", "--no-loop-guard=1"])
def test_demo_rejects_a_value_given_to_the_loop_guard_switch_with_status_2(tmp_path, flag):
    result = subprocess.run(demo_command(tmp_path, 1, flag), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--loop-guard" in result.stderr and flag.split("=")[1] in result.stderr, \
        result.stderr

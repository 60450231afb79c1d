"""The ROS trainer node: ``ros`` backend against a real sim node, ``inprocess`` backend, faults."""
from __future__ import annotations

import dataclasses
import json
import signal
from pathlib import Path

import pytest
from std_msgs.msg import String

from icl_instruction_node.core.parser import parse_instruction
from icl_common.core import topics
from icl_common.ros.nodes import LATCHED_QOS
from icl_policy_node.core.checkpoint import load_checkpoint
from icl_policy_node.core.policy import Policy
from icl_sim_node.core.rewards import SHAPED_REWARD
from icl_sim_node.core.sim_state import TaskRequest
from policy_fixtures import TINY_TRAINING, ros_args, states_of
from ros_harness import NodeProcess, collect

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]


def trainer_args(run_dir: Path, **parameters: object) -> list[str]:
    """ROS args of a seconds-long training run into ``run_dir``."""
    return ros_args(run_dir=run_dir, **{**TINY_TRAINING, "task.objects": ["bread"], **parameters})


def progress_of(messages: list) -> list[dict]:
    """The /training/progress documents received."""
    return [json.loads(m.data) for m in messages]


@pytest.mark.slow
def test_ros_backend_trains_against_a_sim_node_from_the_latched_plan(ros_domain, ros_client, tmp_path):
    plan = parse_instruction("find the bread, take it")
    plans = ros_client.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS)
    plans.publish(String(data=plan.to_json()))
    progress = collect(ros_client, String, topics.TRAINING_PROGRESS_TOPIC)
    requests = collect(ros_client, String, topics.TRAINING_TASK_TOPIC)
    states = collect(ros_client, String, topics.SIM_STATE_TOPIC)
    reward = dataclasses.replace(SHAPED_REWARD, step_penalty=-0.2)  # the sim's own pays -0.05 a step
    args = trainer_args(tmp_path / "run", backend="ros", instruction_from_topic=True,
                        **{"reward.step_penalty": reward.step_penalty})
    with NodeProcess("sim_node", ros_domain, ros_args(stages_topic=topics.TRAINING_TASK_TOPIC)), \
            NodeProcess("trainer", ros_domain, args) as trainer:
        ros_client.spin_until(lambda: not trainer.alive(), 150, "the trainer to finish")
        ros_client.spin_for(0.5)
        assert trainer.process.returncode == 0, trainer.log()[-3000:]
    model = tmp_path / "run" / "checkpoints" / "model.pt"
    policy = Policy.from_checkpoint(model)
    assert policy.plan.text == plan.text and policy.n_actions == 4
    assert {p.name for p in (tmp_path / "run" / "checkpoints").glob("*.pt")} == {"stage1.pt", "stage2.pt",
                                                                                "latest.pt", "model.pt"}
    documents = progress_of(progress)
    assert documents[-1]["done"] and documents[-1]["model"] == str(model)
    episodes = [d for d in documents if "episode" in d]
    assert episodes and all(d["backend"] == "ros" for d in documents)
    assert {"stage", "episode", "success_rate", "epsilon", "sps"} <= set(episodes[-1])
    metrics = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    header, rows = metrics[0].split(","), [row.split(",") for row in metrics[1:]]
    assert "check_episodes" in header and {row[header.index("stage")] for row in rows} == {"1", "2"}, \
        "training episodes of both stages (the budget of 2 counts greedy-check episodes too)"
    sent = [TaskRequest.from_json(m.data) for m in requests]
    assert sent and {r.plan for r in sent} <= {plan.stage(0), plan} and all(r.reward == reward for r in sent)
    paid = [s for s in states_of(states) if s.event == "action" and s.task is not None and s.task.plan == plan]
    assert paid, "the sim verified the trainer's plan"
    for state in paid:  # what the ros backend reports: the sim's reward, paid with the trainer's config
        last = state.task.plan.n_stages - 1
        expected = reward.scaled_step_penalty + sum(reward.completion_reward(i, i == last) for i in state.task.completed)
        assert state.reward == pytest.approx(expected) or (state.reward == 0.0 and not state.task.completed)
    assert any(s.reward == pytest.approx(reward.scaled_step_penalty) for s in paid)


@pytest.mark.slow
def test_inprocess_backend_publishes_progress_and_writes_the_same_checkpoints(ros_domain, ros_client, tmp_path):
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    progress = collect(ros_client, String, topics.TRAINING_PROGRESS_TOPIC)
    every_line = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    rosout = collect(ros_client, Log, "/rosout", every_line)  # rcl's absolute log topic
    plans = ros_client.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS)
    args = trainer_args(tmp_path / "run", instruction_from_topic=True)
    with NodeProcess("trainer", ros_domain, args) as trainer:
        # the plan (and so the training) only once this client hears the trainer's progress
        ros_client.spin_until(lambda: ros_client.node.count_publishers(topics.TRAINING_PROGRESS_TOPIC) == 1
                              and plans.get_subscription_count() == 1, 60, "the trainer node")
        plans.publish(String(data=parse_instruction("find the bread").to_json()))
        ros_client.spin_until(lambda: not trainer.alive(), 150, "the trainer to finish")
        ros_client.spin_for(0.5)
        assert trainer.process.returncode == 0, trainer.log()[-3000:]
    checkpoint = load_checkpoint(tmp_path / "run" / "checkpoints" / "model.pt")
    assert checkpoint.plan["text"] == "find the bread" and checkpoint.n_actions == 3
    documents = progress_of(progress)
    assert documents[-1]["done"] and all(d["backend"] == "inprocess" for d in documents)
    training_loop = [m for m in rosout if m.name == "icl_trainer" and m.msg.startswith("[icl.train] ")]
    assert any(m.msg.startswith("[icl.train] training find the bread in 1 stage(s)") and m.level == Log.INFO
               for m in training_loop), "the training loop's Python logging reaches /rosout"
    assert "[icl.train] training find the bread" in trainer.log(), "and the console, once"
    assert trainer.log().count("[icl.train] training find the bread") == 1


@pytest.mark.slow
def test_trainer_waits_for_a_dead_sim_then_goes_on_and_never_leaves_a_broken_checkpoint(ros_domain, ros_client,
                                                                                         tmp_path):
    progress = collect(ros_client, String, topics.TRAINING_PROGRESS_TOPIC)
    run = tmp_path / "run"
    args = trainer_args(run, backend="ros", answer_timeout=1.0, retry_period=0.5,
                        **{"task.instruction": "find the bread", "curriculum.stage_episodes": 40,
                           "run.checkpoint_every": 1})
    with NodeProcess("trainer", ros_domain, args) as trainer:
        with NodeProcess("sim_node", ros_domain, ros_args(stages_topic=topics.TRAINING_TASK_TOPIC)) as sim:
            ros_client.spin_until(lambda: any("episode" in d for d in progress_of(progress)), 120,
                                  "the first finished episode")
            sim.stop(signal.SIGKILL)
        ros_client.spin_until(lambda: "retrying" in trainer.log() or "did not answer" in trainer.log(), 30,
                              "the trainer to say that the sim is gone")
        assert trainer.alive()
        for checkpoint in (run / "checkpoints").glob("*.pt"):
            load_checkpoint(checkpoint)  # every file there is complete
        with NodeProcess("sim_node", ros_domain, ros_args(stages_topic=topics.TRAINING_TASK_TOPIC)):
            ros_client.spin_until(lambda: not trainer.alive(), 120, "the trainer to finish on the new sim")
        assert trainer.process.returncode == 0, trainer.log()[-3000:]
    assert Policy.from_checkpoint(run / "checkpoints" / "model.pt").n_actions == 3
    assert not list((run / "checkpoints").glob(".*.tmp")), "no temporary file left behind"


@pytest.mark.slow  # imports torch and the trainer: ~6 s
def test_bad_backend_parameter_exits_with_status_2_naming_it(ros_domain):
    with NodeProcess("trainer", ros_domain, ros_args(backend="gazebo")) as trainer:
        assert trainer.process.wait(60) == 2
        assert "unsupported backend 'gazebo'" in trainer.log()


@pytest.mark.slow
def test_sigint_stops_training_at_the_next_episode_with_status_130(ros_domain, ros_client, tmp_path):
    progress = collect(ros_client, String, topics.TRAINING_PROGRESS_TOPIC)
    args = trainer_args(tmp_path / "run", **{"task.instruction": "find the bread", "curriculum.stage_episodes": 100_000})
    with NodeProcess("trainer", ros_domain, args) as trainer:
        ros_client.spin_until(lambda: any("episode" in d for d in progress_of(progress)), 120, "training to run")
        assert trainer.stop(signal.SIGINT, timeout=30) == 130, trainer.log()[-2000:]
    assert "training interrupted" in trainer.log()
    assert not (tmp_path / "run" / "checkpoints" / "model.pt").exists()

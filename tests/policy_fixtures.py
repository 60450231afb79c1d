"""Fixtures of the policy-node, trainer-node and graph tests: a small trained checkpoint, ROS args.

``tiny_checkpoint`` trains the paper's instruction for a few episodes per stage with the trainer
engineer's API (about 10 s on one core): a real, loadable checkpoint with all five actions, not
a good policy. Tests that need a policy that succeeds use the shipped checkpoint instead.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any, Iterable, Iterator

import pytest

#: Training settings of a run that takes seconds (every stage, two episodes each).
TINY_TRAINING: dict[str, Any] = {
    "objects": (), "stage_episodes": 2, "min_stage_episodes": 0, "pretrain_frames": 60, "pretrain_epochs": 1,
    "n_envs": 2, "learning_starts": 8, "batch_size": 8, "maxtime": 8, "checkpoint_every": 1000,
}


def _parameter_text(value: Any) -> str:
    """A parameter value as ``-p`` reads it: booleans lower-case, sequences as YAML lists."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return json.dumps(list(value))
    return str(value)


def ros_args(**parameters: Any) -> list[str]:
    """``--ros-args -p name:=value ...``."""
    return ["--ros-args"] + [part for name, value in parameters.items()
                             for part in ("-p", f"{name}:={_parameter_text(value)}")]


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A checkpoint of a seconds-long training run on the paper's instruction (seeded)."""
    from icl_policy_node.config import TrainConfig
    from icl_policy_node.session import start_run

    folder = tmp_path_factory.mktemp("tiny_run")
    result = start_run(TrainConfig(runs_dir=str(folder), seed=3, **TINY_TRAINING), show_progress=False,
                       run_dir=folder / "run")
    yield result.model_path
    shutil.rmtree(folder, ignore_errors=True)


def states_of(messages: Iterable[Any]) -> list[dict[str, Any]]:
    """The JSON documents of a list of std_msgs/String messages."""
    return [json.loads(message.data) for message in messages]


def paper_plan_json() -> str:
    """The plan of the paper's example instruction, as the instruction node publishes it."""
    from icl_instruction_node.parser import parse_instruction
    from icl_sim_node.tasks import PAPER_INSTRUCTION

    return parse_instruction(PAPER_INSTRUCTION).to_json()


def start_graph(client: Any) -> tuple[dict[str, list], Any]:
    """Collect /sim/state, /policy/status and /cmd_vel on ``client``; return them and a latched
    publisher of /instruction/stages (the nodes themselves are started by the test)."""
    from geometry_msgs.msg import Twist
    from std_msgs.msg import String

    from icl_instruction_node.ros_common import LATCHED_QOS
    from ros_harness import collect

    received = {"states": collect(client, String, "/sim/state"), "status": collect(client, String, "/policy/status"),
                "twists": collect(client, Twist, "/cmd_vel", qos=10)}
    return received, client.node.create_publisher(String, "/instruction/stages", LATCHED_QOS)


def last_status(received: dict[str, list]) -> dict[str, Any]:
    """The newest /policy/status document ({} before the first)."""
    return json.loads(received["status"][-1].data) if received["status"] else {}

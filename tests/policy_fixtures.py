"""Helpers of the training, policy-node, trainer-node and graph tests: quick training settings,
ROS args, the graph's outputs, a policy's greedy rollout in process. Their fixtures (``tiny_checkpoint``, ``encoder_file``) are in
conftest.py; ``tiny_checkpoint`` trains with :data:`TINY_TRAINING` (about 10 s on one core).
Tests that need a policy that succeeds use the shipped checkpoint instead.
"""
from __future__ import annotations

import json

import numpy as np
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

from icl_sim_node.core.sim_state import SimState

if TYPE_CHECKING:
    from icl_policy_node.core.train_config import TrainConfig

#: A two-stage instruction for tests of the trainer's mechanics.
TWO_STAGES = "find the bread, take it"
#: Sim seed of the graph tests with ``tiny_checkpoint``: from its start poses (the first two
#: episodes') that policy neither fails (a wrong pick) nor succeeds within 30 steps.
TINY_SIM_SEED = 2
#: Training settings of a run that takes seconds (every stage, two episodes each).
TINY_TRAINING: dict[str, Any] = {
    "task.objects": (), "curriculum.stage_episodes": 2, "curriculum.min_stage_episodes": 0, "encoder.pretrain_frames": 60, "encoder.pretrain_epochs": 1,
    "run.n_envs": 2, "optimisation.learning_starts": 8, "optimisation.batch_size": 8, "task.maxtime": 8, "run.checkpoint_every": 1000,
    "run.final_eval_episodes": 2, "curriculum.stage_retries": 0,  # seconds-long: no stage is retried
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


def tiny_config(runs_dir: Path, encoder_file: Path, **changes: object) -> "TrainConfig":
    """A quick config on the tiny layout (64 px, 4 envs, short stages)."""
    from icl_policy_node.core.train_config import TrainConfig

    base = TrainConfig().replace(seed=3, **{"task.instruction": TWO_STAGES, "task.objects": ("bread", "vase"), "task.layout": "tiny", "task.image_size": 64, "encoder.weights": str(encoder_file), "run.runs_dir": str(runs_dir), "run.exp_name": "test", "run.n_envs": 4, "task.maxtime": 25, "curriculum.stage_episodes": 40, "curriculum.min_stage_episodes": 10, "optimisation.learning_starts": 64, "optimisation.batch_size": 32, "dqn.replay_capacity": 5_000, "run.checkpoint_every": 15, "exploration.epsilon_decay_fraction": 0.5, "checks.success_window": 20, "checks.every": 10, "run.final_eval_episodes": 3, "curriculum.stage_retries": 0})
    return base.replace(**changes)


def states_of(messages: Iterable[Any]) -> list[SimState]:
    """The ``/sim/state`` documents of a list of std_msgs/String messages."""
    return [SimState.from_json(message.data) for message in messages]


def paper_plan_json() -> str:
    """The plan of the paper's example instruction, as the instruction node publishes it."""
    from icl_instruction_node.core.parser import PAPER_PLAN

    return PAPER_PLAN.to_json()


def greedy_rollout(checkpoint: Path, seed: int, instruction: str, max_steps: int = 200, layout: str | None = None,
                   loop_guard: bool = False) -> int | None:
    """Steps the policy needs in process for ``instruction``, from the start pose a sim node with
    ``seed`` (and ``layout``, default the checkpoint's) gives it, through a per-episode loop guard
    when ``loop_guard`` (None: no success within ``max_steps``)."""
    from icl_instruction_node.core.parser import parse_instruction
    from icl_policy_node.core.loop_guard import LoopGuard
    from icl_policy_node.core.policy import Policy
    from icl_sim_node.core.sim_config import SimNodeConfig
    from icl_sim_node.core.sim_session import SimSession
    from icl_sim_node.core.world import KitchenWorld, WorldConfig

    policy = Policy.from_checkpoint(checkpoint)
    plan = parse_instruction(instruction)
    guard = LoopGuard() if loop_guard else None
    config = WorldConfig(layout=layout or policy.config.task.layout, image_size=policy.config.task.image_size, seed=seed)
    with KitchenWorld(config) as world:
        session = SimSession(world, start_set=SimNodeConfig().start_set, seed=seed)  # what the sim node does
        session.reset()
        session.set_plan(plan.to_json())  # the plan restarts the unmoved first episode by the start rule
        for step in range(1, max_steps + 1):
            action, _ = policy.act(world.render(), plan, guard)
            _, document = session.act(action)
            if document.task is not None and document.task.done:
                return step if document.task.success else None
    return None


def start_graph(client: Any) -> tuple[dict[str, list], Any]:
    """Collect /sim/state, /policy/status and /cmd_vel on ``client``; return them and a latched
    publisher of /instruction/stages (the nodes themselves are started by the test)."""
    from geometry_msgs.msg import Twist
    from std_msgs.msg import String

    from icl_common.core import topics
    from icl_common.ros.nodes import LATCHED_QOS
    from ros_harness import collect

    received = {"states": collect(client, String, topics.SIM_STATE_TOPIC),
                "status": collect(client, String, topics.POLICY_STATUS_TOPIC),
                "twists": collect(client, Twist, topics.CMD_VEL_TOPIC, qos=10)}
    return received, client.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS)


def last_status(received: dict[str, list]) -> dict[str, Any]:
    """The newest /policy/status document ({} before the first)."""
    return json.loads(received["status"][-1].data) if received["status"] else {}


def choose_actions(monkeypatch: Any, choose: Any) -> None:
    """Make every evaluation episode's greedy choice ``choose()`` (an action id): the evaluated policy's
    Q-values put that action on top."""
    from icl_policy_node.training.evaluate import PolicyActor

    def q_values(self: PolicyActor, features: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        q = np.zeros((len(features), len(self.allowed)), np.float32)
        q[:, choose()] = 1.0
        return q

    monkeypatch.setattr(PolicyActor, "q_values", q_values)

"""Helpers of the training, policy-node, trainer-node and graph tests: quick training settings,
ROS args, the graph's outputs, a policy's greedy rollout in process. Their fixtures (``tiny_checkpoint``, ``encoder_file``) are in
conftest.py; ``tiny_checkpoint`` trains with :data:`TINY_TRAINING` (about 10 s on one core).
Tests that need a policy that succeeds use the shipped checkpoint instead.
"""
from __future__ import annotations

import json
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
    "objects": (), "stage_episodes": 2, "min_stage_episodes": 0, "pretrain_frames": 60, "pretrain_epochs": 1,
    "n_envs": 2, "learning_starts": 8, "batch_size": 8, "maxtime": 8, "checkpoint_every": 1000,
    "final_eval_episodes": 2, "stage_retries": 0,  # seconds-long: no stage is retried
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

    base = TrainConfig(instruction=TWO_STAGES, objects=("bread", "vase"), layout="tiny", image_size=64,
                       encoder_weights=str(encoder_file), runs_dir=str(runs_dir), exp_name="test", seed=3,
                       n_envs=4, maxtime=25, stage_episodes=40, min_stage_episodes=10, learning_starts=64,
                       batch_size=32, replay_capacity=5_000, checkpoint_every=15, epsilon_decay_fraction=0.5,
                       success_window=20, greedy_check_every=10, final_eval_episodes=3, stage_retries=0)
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
    config = WorldConfig(layout=layout or policy.config.layout, image_size=policy.config.image_size, seed=seed)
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

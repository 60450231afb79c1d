"""The default preset learns: a short run on the tiny layout reaches greedy success well above a
random policy's."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from icl_instruction_node.core.parser import parse_instruction
from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_policy_node.core.train_config import TrainConfig, preset
from icl_policy_node.core.encoders import load_encoder
from icl_policy_node.training.evaluate import evaluate
from icl_policy_node.training.pretrain import pretrain_sim_encoder, save_encoder
from icl_policy_node.training.training_run import start_run

INSTRUCTION = "find the bowl"  # the bowl sits in a corner of the tiny kitchen


def random_success(config: TrainConfig, encoder_path: Path, episodes: int = 100) -> float:
    """Success rate of uniformly random actions from the held-out start poses."""
    plan = parse_instruction(config.task.instruction)
    backend = InProcessBackend.from_config(config, load_encoder("sim", encoder_path), start_set="heldout", n_envs=1)
    rng = np.random.default_rng(0)
    successes = 0
    for episode in range(episodes):
        backend.reset(0, plan, episode)
        for _ in range(config.task.maxtime):
            result = backend.step(0, int(rng.integers(plan.n_actions)))
            if result.terminated:
                successes += result.success
                break
    backend.close()
    return successes / episodes


@pytest.mark.slow
def test_the_default_preset_learns_beyond_a_random_policy(tmp_path: Path) -> None:
    """The default preset, every learning setting as it ships, scaled down only in the world and
    the budget: the tiny layout at 64 px, 30 steps an episode, 600 episodes. (Its second stage,
    taking the bowl, needs more than a thousand episodes at this scale: the curriculum's mechanics
    are tested on their own in test_train.py.)"""
    encoder_path = save_encoder(tmp_path / "encoder_sim.pt", pretrain_sim_encoder("tiny", 64, 300, 6, seed=0), "tiny")
    config = preset("default").replace(seed=1, **{
        "task.instruction": INSTRUCTION, "task.objects": ("bowl",), "task.layout": "tiny", "task.image_size": 64,
        "task.maxtime": 30, "curriculum.stage_episodes": 600, "encoder.weights": str(encoder_path),
        "run.runs_dir": str(tmp_path / "runs"), "run.final_eval_episodes": 0})  # evaluated below
    assert config.fields().keys() == TrainConfig().fields().keys()
    changed = {key for key, value in config.fields().items() if TrainConfig().fields()[key] != value}
    assert changed <= {"seed", "task.instruction", "task.objects", "task.layout", "task.image_size", "task.maxtime",
                       "curriculum.stage_episodes", "encoder.weights", "run.runs_dir", "run.final_eval_episodes"}
    result = start_run(config, show_progress=False)
    report = evaluate(result.model_path, episodes=60, poses="heldout")
    baseline = random_success(config, encoder_path)
    assert report.stage == 1 and report.stage_text == INSTRUCTION
    assert baseline < 0.45
    # seeds 1, 2, 3 reached 0.90 [0.80, 0.95], 0.65 [0.52, 0.76], 0.77 [0.65, 0.86] (Wilson 95 %) on
    # these 60 held-out episodes, against 0.21 for random
    # actions (100 episodes): the margin is what all three cleared
    assert report.success_rate >= baseline + 0.3, (report.success_rate, baseline)

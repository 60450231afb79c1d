"""A short curriculum run on the tiny layout learns: greedy success well above a random policy's."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from icl_instruction_node.core.parser import parse_instruction
from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.core.encoders import load_encoder
from icl_policy_node.training.evaluate import evaluate
from icl_policy_node.training.pretrain import pretrain_sim_encoder, save_encoder
from icl_policy_node.training.training_run import start_run

INSTRUCTION = "find the bowl, take it"  # the bowl sits in a corner: a random policy rarely gets it in 30 steps


def random_success(config: TrainConfig, encoder_path: Path, episodes: int = 100) -> float:
    """Success rate of uniformly random actions from the held-out start poses."""
    plan = parse_instruction(config.instruction)
    backend = InProcessBackend.from_config(config, load_encoder("sim", encoder_path), start_set="heldout", n_envs=1)
    rng = np.random.default_rng(0)
    successes = 0
    for episode in range(episodes):
        backend.reset(0, plan, episode)
        for _ in range(config.maxtime):
            result = backend.step(0, int(rng.integers(plan.n_actions)))
            if result.terminated:
                successes += result.success
                break
    backend.close()
    return successes / episodes


@pytest.mark.slow
def test_curriculum_training_beats_a_random_policy(tmp_path: Path) -> None:
    encoder_path = save_encoder(tmp_path / "encoder_sim.pt", pretrain_sim_encoder("tiny", 64, 300, 6, seed=0), "tiny")
    config = TrainConfig(instruction=INSTRUCTION, objects=("bowl",), layout="tiny", image_size=64,
                         encoder_weights=str(encoder_path), runs_dir=str(tmp_path / "runs"), seed=1, n_envs=4,
                         maxtime=30, stage_episodes=400, min_stage_episodes=50, learning_starts=200, batch_size=64,
                         updates_per_step=0.5, target_sync_updates=100, replay_capacity=20_000, checkpoint_every=100,
                         epsilon_decay_fraction=0.4, guide_fraction=0.0, stage_retries=0,  # as its margin was measured
                         target_tau=0.02, policy_network="online",  # (session 17: see below)
                         final_eval_episodes=0)  # evaluated below
    result = start_run(config, show_progress=False)
    report = evaluate(result.model_path, episodes=60, poses="heldout")
    baseline = random_success(config, encoder_path)
    assert report.stage == 2 and report.stage_text == INSTRUCTION
    assert baseline < 0.2
    # with the episode core's start rule, seeds 1, 2, 3 reached 0.45, 0.80, 0.58 here (60 held-out episodes):
    # a short DQN run varies a lot between seeds, so the margin is what all three cleared. Session 17's
    # default (a target synced every 100 updates instead of Polyak-averaged; the target acting once a
    # check reached 0.85) learns slower at this scale: seed 1 reached 0.20 with the hard target alone
    # and 0.00 with both (one thread), so the test keeps the Polyak target and the online network
    assert report.success_rate >= baseline + 0.25, (report.success_rate, baseline)

"""Rehearsal of earlier stages: the kept transitions, their per-row action masks in the TD target,
the trainer's minibatches, and the memory surviving a resumed run."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_policy_node.training.dqn import DQNLearner, double_dqn_targets
from icl_policy_node.training.replay_buffer import Batch, RehearsalMemory, ReplayBuffer, concatenate
from icl_policy_node.training.training_run import resume_run, start_run
from policy_fixtures import tiny_config
from test_dqn import FEATURE_DIM, make_batch, make_learner


def filled_buffer(count: int, token: int, seed: int = 0) -> ReplayBuffer:
    """A buffer of ``count`` transitions whose actions number them 0.. and whose tokens are ``token``."""
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(50, FEATURE_DIM, 5, seed=seed)
    for first in range(0, count, 10):  # in slices, as the trainer adds them
        size = min(10, count - first)
        buffer.add(rng.normal(size=(size, FEATURE_DIM)).astype(np.float32), np.full((size, 5), token),
                   np.arange(first, first + size), np.zeros(size, np.float32),
                   rng.normal(size=(size, FEATURE_DIM)).astype(np.float32), np.full(size, 0.9, np.float32))
    return buffer


def test_latest_gives_the_newest_transitions_oldest_first_across_the_wrap() -> None:
    buffer = filled_buffer(70, token=1)  # capacity 50: transitions 20..69 are left
    np.testing.assert_array_equal(buffer.latest(5).actions, [65, 66, 67, 68, 69])
    np.testing.assert_array_equal(buffer.latest(500).actions, np.arange(20, 70))


def test_the_memory_samples_every_kept_stage_with_its_own_padded_mask() -> None:
    memory = RehearsalMemory(seed=0)
    memory.keep(0, filled_buffer(30, token=1), np.array([True, True, True]), count=10)
    memory.keep(1, filled_buffer(30, token=2), np.array([True, True, True, True]), count=10)
    assert len(memory) == 20
    batch = memory.sample(400, n_actions=5)
    assert len(batch) == 400 and batch.allowed.shape == (400, 5)
    stage_of_row = batch.tokens[:, 0]
    assert set(stage_of_row.tolist()) == {1, 2} and 120 < (stage_of_row == 1).sum() < 280  # stages drawn alike
    np.testing.assert_array_equal(batch.allowed[stage_of_row == 1], np.tile([True] * 3 + [False] * 2, (1, 1)).repeat(
        (stage_of_row == 1).sum(), axis=0))
    assert batch.allowed[stage_of_row == 2, :4].all() and not batch.allowed[stage_of_row == 2, 4].any()
    assert set(batch.actions.tolist()) <= set(range(20, 30))  # only the last 10 of each stage were kept


def test_an_empty_memory_or_stage_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="rehearsal memory is empty"):
        RehearsalMemory().sample(4, 3)
    with pytest.raises(ValueError, match="stage 2 left no transitions"):
        RehearsalMemory().keep(1, ReplayBuffer(5, FEATURE_DIM, 5), np.ones(3, bool), 5)


def test_the_memory_round_trips_and_a_resume_drops_stages_not_yet_finished(tmp_path: Path) -> None:
    memory = RehearsalMemory()
    for stage in range(3):
        memory.keep(stage, filled_buffer(12, token=stage + 1), np.ones(3 + stage, bool), count=6)
    memory.save(tmp_path / "rehearsal.npz")
    assert not list(tmp_path.glob(".*.tmp"))
    loaded = RehearsalMemory()
    loaded.load(tmp_path / "rehearsal.npz", before_stage=2)
    assert sorted(loaded.stages) == [0, 1]
    for stage in (0, 1):
        (kept, mask), (again, mask_again) = memory.stages[stage], loaded.stages[stage]
        np.testing.assert_array_equal(kept.features, again.features)
        np.testing.assert_array_equal(mask, mask_again)


def test_each_row_bootstraps_only_through_its_own_stages_actions() -> None:
    learner = make_learner()
    learner.grow_actions(4)
    batch = make_batch(64)
    with torch.no_grad():  # action 3 (the new one) looks best by far everywhere
        learner.online.advantage.bias[3] += 1e6
        learner.target.advantage.bias[3] += 1e6
    old_rows = np.zeros(64, bool)
    old_rows[:32] = True
    allowed = np.ones((64, 4), bool)
    allowed[old_rows, 3] = False  # rows of an earlier stage that had 3 actions
    loss = learner.td_loss(Batch(**{**batch.__dict__, "allowed": allowed}))
    with torch.no_grad():
        next_features, tokens = torch.from_numpy(batch.next_features), torch.from_numpy(batch.tokens)
        next_q = learner.online(next_features, tokens).masked_fill(~torch.from_numpy(allowed), -torch.inf)
        rewards, discounts = torch.from_numpy(batch.rewards), torch.from_numpy(batch.discounts)
        next_target = learner.target(next_features, tokens)
        targets = double_dqn_targets(rewards, discounts, next_q, next_target)
        unmasked = double_dqn_targets(rewards, discounts, learner.online(next_features, tokens), next_target)
        q_taken = learner.online(torch.from_numpy(batch.features), tokens).gather(
            1, torch.from_numpy(batch.actions)[:, None]).squeeze(1)
    torch.testing.assert_close(loss, torch.nn.functional.huber_loss(q_taken, targets, delta=1.0))
    bootstrapped = discounts > 0
    assert torch.equal(targets[32:], unmasked[32:])  # this stage's rows may use action 3
    assert (targets[:32] != unmasked[:32])[bootstrapped[:32]].all()  # the earlier stage's may not


def test_concatenate_keeps_every_row_and_mask() -> None:
    first, second = make_batch(3).with_allowed(np.ones(3, bool)), make_batch(2, seed=1).with_allowed(np.zeros(3, bool))
    both = concatenate([first, second])
    assert len(both) == 5 and both.allowed.sum() == 9
    np.testing.assert_array_equal(both.actions, np.concatenate([first.actions, second.actions]))


def test_the_rehearsal_fraction_is_bounded() -> None:
    with pytest.raises(ConfigError, match="rehearsal_fraction"):
        TrainConfig(rehearsal_fraction=1.0)
    with pytest.raises(ConfigError, match="rehearsal_capacity"):
        TrainConfig(rehearsal_capacity=0)


@pytest.mark.slow
def test_later_stages_train_on_kept_transitions_of_earlier_ones_and_a_resume_keeps_them(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    batches: list[Batch] = []
    honest_update = DQNLearner.update

    def update(self: DQNLearner, batch: Batch) -> float:
        batches.append(batch)
        return honest_update(self, batch)

    monkeypatch.setattr(DQNLearner, "update", update)
    config = tiny_config(tmp_path, encoder_file, rehearsal_fraction=0.25, rehearsal_capacity=200)
    run = start_run(config, show_progress=False)
    memory = RehearsalMemory()
    memory.load(run.run_dir / "rehearsal.npz", before_stage=9)
    assert sorted(memory.stages) == [0, 1] and len(memory.stages[0][0]) == 200
    stage1_tokens = {tuple(row) for row in memory.stages[0][0].tokens}
    first_stage = [b for b in batches if b.allowed is None]
    later = [b for b in batches if b.allowed is not None]
    assert first_stage and later  # stage 1 had nothing to rehearse; stage 2 did
    for batch in later:
        assert len(batch) == config.batch_size
        rehearsed = np.array([tuple(row) in stage1_tokens for row in batch.tokens])
        assert rehearsed.sum() == round(0.25 * config.batch_size)
        assert not batch.allowed[rehearsed, 3].any() and batch.allowed[~rehearsed].all()  # stage 1 never picked
    # a resumed run (its checkpoint in stage 2) rehearses the same kept stage-1 transitions
    latest = run.run_dir / "checkpoints" / "latest.pt"
    (run.run_dir / "checkpoints" / "stage1.pt").replace(latest)
    batches.clear()
    resume_run(run.run_dir, show_progress=False)
    assert batches and all(b.allowed is not None for b in batches)
    assert any(tuple(row) in stage1_tokens for b in batches for row in b.tokens)

"""Rehearsal of earlier stages: the kept states and Q-values, the distillation loss beside the TD
loss, the trainer's updates, and the memory surviving a resumed run."""
from __future__ import annotations

import shutil

from pathlib import Path

import numpy as np
import pytest
import torch

from icl_policy_node.core.policy import Policy
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_policy_node.training.dqn import DQNLearner
from icl_policy_node.training.replay_buffer import Batch, RehearsalBatch, RehearsalMemory, ReplayBuffer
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


def q_of_stage(width: int, masked: tuple[int, ...] = ()):
    """A Q-function whose values name the stage (the token) and the action: token * 10 + action."""
    def q_function(features: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        q = (tokens[:, :1] * 10 + np.arange(width)[None, :]).astype(np.float32)
        q[:, list(masked)] = np.nan
        return q
    return q_function


def test_the_memory_samples_every_kept_stage_with_its_q_values_padded_and_masked() -> None:
    memory = RehearsalMemory(seed=0)
    memory.keep(0, filled_buffer(30, token=1), 10, q_of_stage(3))
    memory.keep(1, filled_buffer(30, token=2), 10, q_of_stage(5, masked=(3,)))
    assert len(memory) == 20
    batch = memory.sample(400)
    assert batch.q_values.shape == batch.allowed.shape == (400, 5) and len(batch.features) == 400
    first = batch.tokens[:, 0] == 1
    assert set(batch.tokens[:, 0].tolist()) == {1, 2} and 120 < first.sum() < 280  # stages drawn alike
    assert (batch.allowed[first] == [True, True, True, False, False]).all()
    assert (batch.allowed[~first] == [True, True, True, False, True]).all()  # the stage masked action 3
    np.testing.assert_array_equal(batch.q_values[first][:, :3], np.tile([10, 11, 12], (first.sum(), 1)))
    assert np.isfinite(batch.q_values).all() and (batch.q_values[~batch.allowed] == 0).all()
    kept_features = {row.tobytes() for row in memory.stages[0]["features"]}
    assert len(kept_features) == 10  # the last 10 transitions' states


def test_an_empty_memory_or_stage_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="rehearsal memory is empty"):
        RehearsalMemory().sample(4)
    with pytest.raises(ValueError, match="stage 2 left no transitions"):
        RehearsalMemory().keep(1, ReplayBuffer(5, FEATURE_DIM, 5), 5, q_of_stage(3))


def test_the_memory_round_trips_and_a_resume_drops_stages_not_yet_finished(tmp_path: Path) -> None:
    memory = RehearsalMemory()
    for stage in range(3):
        memory.keep(stage, filled_buffer(12, token=stage + 1), 6, q_of_stage(3 + stage))
    memory.save(tmp_path / "rehearsal.npz")
    assert not list(tmp_path.glob(".*.tmp"))
    loaded = RehearsalMemory()
    loaded.load(tmp_path / "rehearsal.npz", before_stage=2)
    assert sorted(loaded.stages) == [0, 1]
    for stage in (0, 1):
        for name in RehearsalMemory.FIELDS:
            np.testing.assert_array_equal(memory.stages[stage][name], loaded.stages[stage][name])


def test_distillation_pulls_the_kept_q_values_back_and_ignores_masked_columns() -> None:
    learner, batch = make_learner(), make_batch(32)
    learner.grow_actions(4)
    targets = np.full((32, 4), 3.0, np.float32)
    allowed = np.ones((32, 4), bool)
    allowed[:, 3] = False  # an earlier stage with 3 actions
    targets[:, 3] = 1e6  # must be ignored
    rehearsal = RehearsalBatch(batch.features, batch.tokens, targets, allowed)
    with torch.no_grad():
        q = learner.online(torch.from_numpy(batch.features), torch.from_numpy(batch.tokens))[:, :3]
    torch.testing.assert_close(learner.distillation_loss(rehearsal),
                               torch.nn.functional.huber_loss(q, torch.full_like(q, 3.0), delta=1.0))
    td_alone, kept_alone = learner.td_loss(batch).item(), learner.distillation_loss(rehearsal).item()
    assert learner.update(batch, rehearsal) == pytest.approx((td_alone + kept_alone) / 2, rel=1e-5)  # row mean
    without = make_learner()
    without.grow_actions(4)
    for _ in range(30):
        learner.update(batch, rehearsal)
        without.update(batch)
    assert learner.distillation_loss(rehearsal).item() < 0.5 * without.distillation_loss(rehearsal).item()


def test_the_rehearsal_fraction_is_bounded() -> None:
    with pytest.raises(ConfigError, match="rehearsal_fraction"):
        TrainConfig(rehearsal_fraction=1.0)
    with pytest.raises(ConfigError, match="rehearsal_capacity"):
        TrainConfig(rehearsal_capacity=0)


@pytest.mark.slow
def test_later_stages_distil_the_kept_q_values_of_earlier_ones_and_a_resume_keeps_them(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    updates: list[tuple[Batch, RehearsalBatch | None]] = []
    honest_update = DQNLearner.update

    def update(self: DQNLearner, batch: Batch, rehearsal: RehearsalBatch | None = None) -> float:
        updates.append((batch, rehearsal))
        return honest_update(self, batch, rehearsal)

    monkeypatch.setattr(DQNLearner, "update", update)
    config = tiny_config(tmp_path, encoder_file, rehearsal_fraction=0.25, rehearsal_capacity=200)
    run = start_run(config, show_progress=False)
    memory = RehearsalMemory()
    memory.load(run.run_dir / "rehearsal.npz", before_stage=9)
    assert sorted(memory.stages) == [0, 1] and len(memory.stages[0]["tokens"]) == 200
    assert memory.stages[0]["q_values"].shape[1] == 3 and memory.stages[1]["q_values"].shape[1] == 4
    stage1 = Policy.from_checkpoint(run.run_dir / "checkpoints" / "stage1.pt", "cpu")  # its kept weights gave them
    with torch.no_grad():
        q = stage1.network(torch.from_numpy(memory.stages[0]["features"][:20]),
                           torch.from_numpy(memory.stages[0]["tokens"][:20])).numpy()
    np.testing.assert_allclose(memory.stages[0]["q_values"][:20], q, rtol=1e-4, atol=1e-4)
    first, later = [u for u in updates if u[1] is None], [u for u in updates if u[1] is not None]
    assert first and later  # stage 1 had nothing to rehearse; stage 2 did
    stage1_tokens = {row.tobytes() for row in memory.stages[0]["tokens"]}
    for batch, rehearsal in later:
        assert len(batch.actions) + len(rehearsal.tokens) == config.batch_size
        assert len(rehearsal.tokens) == round(0.25 * config.batch_size)
        assert all(row.tobytes() in stage1_tokens for row in rehearsal.tokens)
        assert rehearsal.allowed[:, :3].all() and not rehearsal.allowed[:, 3:].any()
    # a resumed run (its checkpoint in stage 2) rehearses the same kept stage-1 rows
    shutil.copy(run.run_dir / "checkpoints" / "stage1.pt", run.run_dir / "checkpoints" / "latest.pt")
    updates.clear()
    resume_run(run.run_dir, show_progress=False)
    assert updates and all(rehearsal is not None for _, rehearsal in updates)

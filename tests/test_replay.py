"""The replay buffer (preallocated arrays, FIFO wrap-around, uniform sampling) and n-step returns."""
from __future__ import annotations

import numpy as np
import pytest

from icl_policy_node.training.replay_buffer import NStepAccumulator, ReplayBuffer


def add_numbered(buffer: ReplayBuffer, start: int, count: int) -> None:
    """Add transitions whose every field encodes its number (to see which ones survive)."""
    numbers = np.arange(start, start + count)
    features = np.repeat(numbers[:, None], buffer.features.shape[1], axis=1).astype(np.float32)
    tokens = np.repeat(numbers[:, None], buffer.tokens.shape[1], axis=1)
    buffer.add(features, tokens, numbers, numbers.astype(np.float32), features + 0.5, (numbers % 2).astype(np.float32))


def test_arrays_are_preallocated() -> None:
    buffer = ReplayBuffer(10, feature_dim=3, max_tokens=4)
    assert buffer.features.shape == (10, 3) and buffer.features.dtype == np.float32
    assert buffer.tokens.shape == (10, 4) and buffer.tokens.dtype == np.int64
    assert len(buffer) == 0


def test_wrap_around_overwrites_the_oldest() -> None:
    buffer = ReplayBuffer(5, feature_dim=2, max_tokens=3)
    add_numbered(buffer, 0, 3)
    assert len(buffer) == 3 and buffer.position == 3
    add_numbered(buffer, 3, 4)  # 3, 4 fill the end, 5, 6 wrap to slots 0, 1
    assert len(buffer) == 5 and buffer.position == 2
    assert buffer.actions.tolist() == [5, 6, 2, 3, 4]
    assert buffer.next_features[:, 0].tolist() == [5.5, 6.5, 2.5, 3.5, 4.5]
    assert buffer.tokens[1].tolist() == [6, 6, 6]


def test_samples_keep_fields_of_one_transition_together() -> None:
    buffer = ReplayBuffer(50, feature_dim=2, max_tokens=3, seed=3)
    add_numbered(buffer, 0, 40)
    add_numbered(buffer, 40, 40)
    batch = buffer.sample(256)
    assert set(batch.actions.tolist()) <= set(range(30, 80))
    assert len(set(batch.actions.tolist())) > 25
    np.testing.assert_array_equal(batch.features[:, 0], batch.actions)
    np.testing.assert_array_equal(batch.rewards, batch.actions)
    np.testing.assert_array_equal(batch.discounts, batch.actions % 2)
    np.testing.assert_array_equal(batch.tokens[:, 2], batch.actions)


def test_sampling_is_seeded() -> None:
    first, second = ReplayBuffer(20, 2, 3, seed=7), ReplayBuffer(20, 2, 3, seed=7)
    add_numbered(first, 0, 20)
    add_numbered(second, 0, 20)
    assert first.sample(10).actions.tolist() == second.sample(10).actions.tolist()


def test_bad_use_is_a_clear_error() -> None:
    buffer = ReplayBuffer(4, 2, 3)
    with pytest.raises(ValueError, match="empty replay buffer"):
        buffer.sample(2)
    with pytest.raises(ValueError, match="cannot add 5 transitions to a buffer of capacity 4"):
        add_numbered(buffer, 0, 5)
    with pytest.raises(ValueError, match="n-step length must be >= 1, got 0"):
        NStepAccumulator(1, 0, 0.9)


def test_n_step_transitions_sum_discounted_rewards() -> None:
    accumulator = NStepAccumulator(n_envs=2, n=3, gamma=0.5)
    feature = [np.full(2, float(i)) for i in range(6)]
    tokens = np.zeros(3, dtype=np.int64)
    emitted = []
    for t in range(4):  # env 0: four steps, no end yet
        emitted += accumulator.push(0, feature[t], tokens, t, 1.0 + t, feature[t + 1], False, False)
    assert accumulator.push(1, feature[0], tokens, 9, 7.0, feature[1], False, False) == []  # env 1 is separate
    assert [e[2] for e in emitted] == [0, 1]
    first = emitted[0]
    np.testing.assert_array_equal(first[0], feature[0])
    assert first[3] == 1.0 + 0.5 * 2.0 + 0.25 * 3.0
    np.testing.assert_array_equal(first[4], feature[3])
    assert first[5] == 0.5**3


def test_n_step_episode_end_flushes_the_window() -> None:
    accumulator = NStepAccumulator(n_envs=1, n=3, gamma=0.5)
    f = [np.full(2, float(i)) for i in range(4)]
    tokens = np.zeros(3, dtype=np.int64)
    accumulator.push(0, f[0], tokens, 0, 0.0, f[1], False, False)
    accumulator.push(0, f[1], tokens, 1, 0.0, f[2], False, False)
    terminal = accumulator.push(0, f[2], tokens, 2, 8.0, f[3], True, True)
    assert [e[2] for e in terminal] == [0, 1, 2]
    assert [e[3] for e in terminal] == [0.25 * 8.0, 0.5 * 8.0, 8.0]
    assert [e[5] for e in terminal] == [0.0, 0.0, 0.0]  # terminated: no bootstrap
    accumulator.push(0, f[0], tokens, 0, 1.0, f[1], False, False)
    truncated = accumulator.push(0, f[1], tokens, 1, 1.0, f[2], False, True)
    assert [e[5] for e in truncated] == [0.25, 0.5]  # time limit: bootstrap after 2 and 1 steps
    assert [e[3] for e in truncated] == [1.5, 1.0]


def test_one_step_accumulator_passes_transitions_through() -> None:
    accumulator = NStepAccumulator(n_envs=1, n=1, gamma=0.9)
    f = np.ones(2)
    (only,) = accumulator.push(0, f, np.zeros(3, dtype=np.int64), 2, -0.05, f * 2, False, False)
    assert only[2:4] == (2, -0.05) and only[5] == 0.9

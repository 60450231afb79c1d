"""Experience replay in preallocated numpy arrays (a ring buffer; never stores images).

A transition holds the frozen image features of the state and of the state n steps later, the
instruction's token ids, the action, the discounted n-step reward and the discount of the
bootstrap term: gamma^k after k steps, or 0 where the episode *terminated* (a time-limit
truncation is not terminal: its target still bootstraps). :class:`NStepAccumulator` turns each
environment's 1-step transitions into such n-step ones (n = 1 gives plain DQN transitions).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Batch:
    """A sampled minibatch (numpy arrays, first axis = batch)."""

    features: np.ndarray
    tokens: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_features: np.ndarray
    discounts: np.ndarray


class ReplayBuffer:
    """Fixed-capacity FIFO of transitions; once full, the oldest are overwritten."""

    @staticmethod
    def bytes_for(capacity: int, feature_dim: int, max_tokens: int) -> int:
        """The memory a buffer of these sizes preallocates."""
        return capacity * (2 * feature_dim * 4 + max_tokens * 8 + 8 + 4 + 4)

    def __init__(self, capacity: int, feature_dim: int, max_tokens: int, seed: int = 0) -> None:
        if capacity < 1 or feature_dim < 1 or max_tokens < 1:
            raise ValueError("capacity, feature_dim and max_tokens must be >= 1, "
                             f"got {capacity}, {feature_dim}, {max_tokens}")
        self.capacity = capacity
        self.features = np.zeros((capacity, feature_dim), dtype=np.float32)
        self.next_features = np.zeros((capacity, feature_dim), dtype=np.float32)
        self.tokens = np.zeros((capacity, max_tokens), dtype=np.int64)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.discounts = np.zeros(capacity, dtype=np.float32)
        self.position = 0  # where the next transition goes
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, features: np.ndarray, tokens: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
            next_features: np.ndarray, discounts: np.ndarray) -> None:
        """Add a batch of N transitions (first axis N; N may exceed what is left before the wrap)."""
        count = len(actions)
        if count > self.capacity:
            raise ValueError(f"cannot add {count} transitions to a buffer of capacity {self.capacity}")
        slots = (self.position + np.arange(count)) % self.capacity
        self.features[slots] = features
        self.tokens[slots] = tokens
        self.actions[slots] = actions
        self.rewards[slots] = rewards
        self.next_features[slots] = next_features
        self.discounts[slots] = discounts
        self.position = int((self.position + count) % self.capacity)
        self.size = min(self.size + count, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """A uniformly random minibatch (with replacement) of the stored transitions."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return self._rows(self.rng.integers(0, self.size, size=batch_size))

    def _rows(self, index: np.ndarray) -> Batch:
        return Batch(self.features[index], self.tokens[index], self.actions[index], self.rewards[index],
                     self.next_features[index], self.discounts[index])


class NStepAccumulator:
    """Per-environment windows of the last ``n`` steps, emitted as n-step transitions."""

    def __init__(self, n_envs: int, n: int, gamma: float) -> None:
        if n < 1:
            raise ValueError(f"n-step length must be >= 1, got {n}")
        self.n = n
        self.gamma = gamma
        self.windows: list[deque[tuple[np.ndarray, np.ndarray, int, float]]] = [deque() for _ in range(n_envs)]

    def push(self, env: int, features: np.ndarray, tokens: np.ndarray, action: int, reward: float,
             next_features: np.ndarray, terminated: bool, episode_over: bool) -> list[tuple]:
        """Record one step of ``env``; returns the transitions it completes, as
        ``(features, tokens, action, n-step reward, next features, discount)`` tuples."""
        window = self.windows[env]
        window.append((features, tokens, action, reward))
        emitted = []
        while window and (len(window) == self.n or episode_over):
            emitted.append(self._oldest(window, next_features, terminated))
            window.popleft()
        return emitted

    def _oldest(self, window: deque, next_features: np.ndarray, terminated: bool) -> tuple:
        features, tokens, action, _ = window[0]
        total = sum(step[3] * self.gamma**i for i, step in enumerate(window))
        discount = 0.0 if terminated else self.gamma ** len(window)
        return features, tokens, action, total, next_features, discount

"""Experience replay in preallocated numpy arrays (a ring buffer; never stores images).

A transition holds the frozen image features of the state and of the state n steps later, the
instruction's token ids, the action, the discounted n-step reward and the discount of the
bootstrap term: gamma^k after k steps, or 0 where the episode *terminated* (a time-limit
truncation is not terminal: its target still bootstraps). :class:`NStepAccumulator` turns each
environment's 1-step transitions into such n-step ones (n = 1 gives plain DQN transitions).
:class:`RehearsalMemory` keeps states of finished curriculum stages and the Q-values their
stage's checked weights gave them, to be kept by later stages (against forgetting).
"""
from __future__ import annotations

from collections import deque
from typing import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from icl_common.core.atomic_files import write_atomically


@dataclass(frozen=True)
class Batch:
    """A sampled minibatch (numpy arrays, first axis = batch)."""

    features: np.ndarray
    tokens: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_features: np.ndarray
    discounts: np.ndarray


@dataclass(frozen=True)
class RehearsalBatch:
    """Kept (state, instruction) rows of earlier stages and the Q-values that stage's checked
    weights gave them; ``allowed`` marks, per row, the columns of its stage's actions."""

    features: np.ndarray
    tokens: np.ndarray
    q_values: np.ndarray  # (rows, widest kept head), float32; unused columns 0
    allowed: np.ndarray  # (rows, widest kept head), bool


class ReplayBuffer:
    """Fixed-capacity FIFO of transitions; once full, the oldest are overwritten."""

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

    def latest(self, count: int) -> Batch:
        """The ``count`` most recently added transitions (all of them if fewer), oldest first."""
        count = min(count, self.size)
        return self._rows((self.position - count + np.arange(count)) % self.capacity)

    def _rows(self, index: np.ndarray) -> Batch:
        return Batch(self.features[index], self.tokens[index], self.actions[index], self.rewards[index],
                     self.next_features[index], self.discounts[index])


class RehearsalMemory:
    """What finished stages leave to be rehearsed: their last transitions' (state, instruction)
    rows and the Q-values the stage's checked weights gave them (:meth:`keep`).

    Replaying them as TD transitions (bootstrapping through a max over actions that the kept,
    mostly greedy data never tried) made forgetting worse; so later stages keep those Q-values
    instead, by distillation (:meth:`DQNLearner.distillation_loss`). :meth:`sample` draws each
    row's stage uniformly, then a row of it. ``save``/``load`` carry the memory over a resumed run.
    """

    FIELDS = ("features", "tokens", "q_values")

    def __init__(self, seed: int = 0) -> None:
        self.stages: dict[int, dict[str, np.ndarray]] = {}  # 0-based stage -> FIELDS arrays
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return sum(len(kept["tokens"]) for kept in self.stages.values())

    def keep(self, stage_index: int, replay: ReplayBuffer, count: int,
             q_function: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
        """Keep the states and instructions of the last ``count`` transitions of ``replay`` as stage
        ``stage_index``'s, with ``q_function(features, tokens)``: its Q-values, NaN where the stage
        masked an action."""
        if len(replay) == 0:
            raise ValueError(f"stage {stage_index + 1} left no transitions to keep")
        rows = replay.latest(count)
        self.stages[stage_index] = {"features": rows.features, "tokens": rows.tokens,
                                    "q_values": np.asarray(q_function(rows.features, rows.tokens), np.float32)}

    def sample(self, size: int) -> RehearsalBatch:
        """``size`` kept rows, their Q-values padded to the widest kept head; ``allowed`` is False
        (and the Q-value 0) where the row's stage had no such action or masked it."""
        if not self.stages:
            raise ValueError("the rehearsal memory is empty")
        kept = list(self.stages.values())
        width = max(stage["q_values"].shape[1] for stage in kept)
        which = self.rng.integers(0, len(kept), size=size)
        features, tokens, q_values, allowed = [], [], [], []
        for position in np.unique(which):
            stage = kept[position]
            index = self.rng.integers(0, len(stage["tokens"]), size=int((which == position).sum()))
            padded = np.pad(stage["q_values"][index], ((0, 0), (0, width - stage["q_values"].shape[1])),
                            constant_values=np.nan)
            features.append(stage["features"][index])
            tokens.append(stage["tokens"][index])
            q_values.append(np.nan_to_num(padded, nan=0.0))
            allowed.append(~np.isnan(padded))
        return RehearsalBatch(*(np.concatenate(parts) for parts in (features, tokens, q_values, allowed)))

    def save(self, path: Path) -> None:
        """Write the memory to ``path`` (.npz) atomically."""
        arrays = {f"{index}/{name}": array for index, kept in self.stages.items() for name, array in kept.items()}
        write_atomically(path, lambda stream: np.savez(stream, **arrays))

    def load(self, path: Path, before_stage: int) -> None:
        """Read what :meth:`save` wrote, keeping the stages before ``before_stage`` (0-based)."""
        stages: dict[int, dict[str, np.ndarray]] = {}
        with np.load(path) as data:
            for key in data.files:
                index, name = key.split("/")
                stages.setdefault(int(index), {})[name] = data[key]
        self.stages = {index: kept for index, kept in sorted(stages.items()) if index < before_stage}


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

"""Experience replay in preallocated numpy arrays (a ring buffer; never stores images).

A transition holds the frozen image features of the state and of the state n steps later, the
instruction's token ids, the action, the discounted n-step reward and the discount of the
bootstrap term: gamma^k after k steps, or 0 where the episode *terminated* (a time-limit
truncation is not terminal: its target still bootstraps). :class:`NStepAccumulator` turns each
environment's 1-step transitions into such n-step ones (n = 1 gives plain DQN transitions).
:class:`RehearsalMemory` keeps transitions of finished curriculum stages, each with the actions its
stage allowed, to be replayed beside the current stage's (against forgetting).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, fields, replace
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
    #: (batch, n_actions) bool: the actions each row may bootstrap through (its stage's); None: the
    #: learner's current ones for every row
    allowed: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.actions)

    def with_allowed(self, allowed: np.ndarray) -> "Batch":
        """This batch with every row allowed the actions of the 1-d mask ``allowed``."""
        return replace(self, allowed=np.broadcast_to(allowed, (len(self), len(allowed))).copy())

    def rows(self, index: np.ndarray) -> "Batch":
        """The rows ``index`` of this batch."""
        return Batch(**{f.name: None if getattr(self, f.name) is None else getattr(self, f.name)[index]
                        for f in fields(self)})


def concatenate(batches: list[Batch]) -> Batch:
    """One batch of every row of ``batches`` (each with an ``allowed`` mask of the same width)."""
    return Batch(**{f.name: np.concatenate([getattr(b, f.name) for b in batches]) for f in fields(Batch)})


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
    """Transitions kept from finished stages (:meth:`keep`), sampled beside the current stage's.

    Each kept stage holds its last transitions and the actions it allowed, so that its rows
    bootstrap only through those (a later stage's new action was never trained in its context).
    :meth:`sample` draws each row's stage uniformly, then a transition of it. ``save``/``load``
    carry the memory over a resumed run (the replay buffer itself is not saved).
    """

    def __init__(self, seed: int = 0) -> None:
        self.stages: dict[int, tuple[Batch, np.ndarray]] = {}  # 0-based stage -> (its rows, its action mask)
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return sum(len(batch) for batch, _ in self.stages.values())

    def keep(self, stage_index: int, replay: ReplayBuffer, allowed: np.ndarray, count: int) -> None:
        """Keep the last ``count`` transitions of ``replay`` as stage ``stage_index``'s, allowed ``allowed``."""
        if len(replay) == 0:
            raise ValueError(f"stage {stage_index + 1} left no transitions to keep")
        self.stages[stage_index] = (replay.latest(count), np.asarray(allowed, dtype=bool))

    def sample(self, size: int, n_actions: int) -> Batch:
        """``size`` kept transitions with their stages' masks, padded with False to ``n_actions``."""
        if not self.stages:
            raise ValueError("the rehearsal memory is empty")
        kept = list(self.stages.values())
        which = self.rng.integers(0, len(kept), size=size)
        parts = []
        for position in np.unique(which):
            batch, allowed = kept[position]
            mask = np.zeros(n_actions, dtype=bool)
            mask[:len(allowed)] = allowed
            rows = batch.rows(self.rng.integers(0, len(batch), size=int((which == position).sum())))
            parts.append(rows.with_allowed(mask))
        return concatenate(parts)

    def save(self, path: Path) -> None:
        """Write the memory to ``path`` (.npz) atomically."""
        arrays = {}
        for index, (batch, allowed) in self.stages.items():
            arrays.update({f"{index}/{f.name}": getattr(batch, f.name) for f in fields(Batch) if f.name != "allowed"})
            arrays[f"{index}/allowed"] = allowed
        write_atomically(path, lambda stream: np.savez(stream, **arrays))

    def load(self, path: Path, before_stage: int) -> None:
        """Read what :meth:`save` wrote, keeping the stages before ``before_stage`` (0-based)."""
        columns: dict[int, dict[str, np.ndarray]] = {}
        with np.load(path) as data:
            for key in data.files:
                index, name = key.split("/")
                columns.setdefault(int(index), {})[name] = data[key]
        self.stages = {index: (Batch(**{k: v for k, v in values.items() if k != "allowed"}), values["allowed"])
                       for index, values in sorted(columns.items()) if index < before_stage}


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

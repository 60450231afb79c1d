"""Frozen image features, computed once per discrete world state and cached.

The world is a grid: the image of a state (pose, held object, placed objects) never changes, so
the frozen encoder runs once per ``state_key`` and every later visit is a dict lookup. A DQN
update never runs the CNN: the replay buffer stores these features.
"""
from __future__ import annotations

from typing import Callable, Hashable

import numpy as np

from icl_policy_node.core.encoders import FrozenEncoder


class FeatureCache:
    """``state_key -> features`` of the frozen ``encoder``, filled on first visit."""

    def __init__(self, encoder: FrozenEncoder) -> None:
        self.encoder = encoder
        self._rows: dict[Hashable, int] = {}
        self._table = np.zeros((256, encoder.feature_dim), dtype=np.float32)
        self.misses = 0
        self.hits = 0

    def __len__(self) -> int:
        return len(self._rows)

    def features(self, key: Hashable, render: Callable[[], np.ndarray]) -> np.ndarray:
        """The features of state ``key``; ``render()`` (H x W x 3 uint8) is called only on a miss."""
        row = self._rows.get(key)
        if row is None:
            self.misses += 1
            row = self._store(key, self.encoder.encode(render()[None])[0])
        else:
            self.hits += 1
        return self._table[row]

    def _store(self, key: Hashable, features: np.ndarray) -> int:
        row = len(self._rows)
        if row == len(self._table):
            self._table = np.concatenate([self._table, np.zeros_like(self._table)])
        self._table[row] = features
        self._rows[key] = row
        return row

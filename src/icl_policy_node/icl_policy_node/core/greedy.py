"""Choosing actions from Q-values over the actions a stage allows: the one masked argmax of the
policy, the trainer, its guide and its checks."""
from __future__ import annotations

import numpy as np


def masked_argmax(q_values: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """The best allowed action of each row of ``q_values`` (N x A; the lowest id on a tie);
    ``allowed`` is a bool mask over the A actions."""
    return np.where(allowed, q_values, -np.inf).argmax(axis=-1)


def epsilon_greedy(q_values: np.ndarray, allowed: np.ndarray, epsilon: float | np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    """Epsilon-greedy actions for N rows of ``q_values`` over the ``allowed`` actions (``epsilon``: one
    for all rows, or one per row). ``rng`` is drawn from only when an ``epsilon`` > 0, so a greedy
    episode's length never shifts the stream."""
    greedy = masked_argmax(q_values, allowed)
    if np.all(np.asarray(epsilon) <= 0.0):
        return greedy
    explore = rng.random(len(greedy)) < epsilon
    return np.where(explore, rng.choice(np.flatnonzero(allowed), size=len(greedy)), greedy)

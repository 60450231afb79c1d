"""A backend whose features are each environment's :class:`FeatureHistory` stack.

:func:`with_feature_history` wraps any :class:`~icl_policy_node.training.backend.EnvBackend` (the
in-process worlds, the ROS sim) so that ``reset`` and ``step`` return the newest ``frames`` frames'
features, newest first; with one frame it returns the backend itself, unchanged. The trainer, its
greedy checks and ``icl evaluate`` wrap their backends with it, so every consumer of features
(replay, learner, guide, loop guard) sees the model's input and nothing else changes.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from icl_instruction_node.core.plan import Plan

from icl_policy_node.core.feature_history import FeatureHistory, stacked_dim
from icl_policy_node.training.backend import EnvBackend, StepResult


class HistoryBackend:
    """``backend`` with each environment's features stacked over its episode's last ``frames`` frames."""

    def __init__(self, backend: EnvBackend, frames: int) -> None:
        self.inner = backend
        self.n_envs = backend.n_envs
        self.feature_dim = stacked_dim(backend.feature_dim, frames)
        self.histories = [FeatureHistory(frames) for _ in range(backend.n_envs)]

    def __getattr__(self, name: str) -> Any:
        """Everything else (``layout``, ``cache_states``, ...) is the wrapped backend's."""
        return getattr(self.inner, name)

    def reset(self, env: int, plan: Plan, seed: int, layout: str | None = None,
              **options: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """The wrapped reset (``options``: the wrapped backend's own, e.g. the in-process ``start``);
        the environment's history starts again at its first frame."""
        features, info = self.inner.reset(env, plan, seed, layout, **options)
        self.histories[env].reset()
        return self.histories[env].push(features), info

    def step(self, env: int, action: int) -> StepResult:
        """The wrapped step, its features stacked on the environment's history."""
        result = self.inner.step(env, action)
        return dataclasses.replace(result, features=self.histories[env].push(result.features))

    def close(self) -> None:
        """Close the wrapped backend."""
        self.inner.close()


def with_feature_history(backend: EnvBackend, frames: int) -> EnvBackend:
    """``backend`` itself for one frame, else a :class:`HistoryBackend` of ``frames`` frames."""
    return backend if frames == 1 else HistoryBackend(backend, frames)

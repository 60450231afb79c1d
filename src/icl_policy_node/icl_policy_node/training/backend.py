"""The one join between the trainer and where its environments run: :class:`EnvBackend`.

A backend holds ``n_envs`` environments that it resets with a plan and steps one action at a
time, and that return frozen image *features* (never images). The in-process backend
(:mod:`icl_policy_node.training.inprocess_backend`) steps ``icl_sim_node`` worlds directly; the ROS
backend (:mod:`icl_policy_node.ros.ros_backend`) steps a sim node over topics and services behind
the same interface; :mod:`icl_policy_node.training.history_backend` stacks frames on either.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from icl_instruction_node.core.plan import Plan


@dataclass(frozen=True)
class StepResult:
    """What a backend returns for one action in one environment."""

    features: np.ndarray  # frozen image features of the new state (feature_dim,)
    reward: float
    terminated: bool  # the task succeeded or failed for good (not a time limit)
    success: bool
    info: dict[str, Any] = field(default_factory=dict)


class EnvBackend(Protocol):
    """``n_envs`` environments that take a plan, step one action and give back frozen features."""

    n_envs: int
    feature_dim: int

    def reset(self, env: int, plan: Plan, seed: int, layout: str | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode of ``plan`` in environment ``env`` (start pose drawn from ``seed``), in
        ``layout`` (None: the backend's own; a run with several training layouts names one each time)."""
        ...

    def step(self, env: int, action: int) -> StepResult:
        """Apply ``action`` in environment ``env``; the caller handles the step limit."""
        ...

    def close(self) -> None:
        """Release the environments."""
        ...

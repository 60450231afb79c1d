"""The previous stage as the guide of a later stage's exploration (``guide_fraction``).

This is the roll-in of Jump-Start RL (Uchendu et al., ICML 2023), with the curriculum's own
handover point. In a guided training episode the previous stage's kept weights act greedily,
reading the previous stage's text for the episode's plan (stage 4's "find the bowl, take it, go
to the fridge, and place the bowl inside" is guided by stage 3's "find the bowl, take it, go to
the fridge"), until the previous stage's subtasks are done; then the stage's own epsilon-greedy
policy takes over. Every transition is stored with the stage's own text, so the learner trains
off-policy on states it could not yet reach by itself: the holding-the-bowl-at-the-fridge states
of an object whose carrying it has not learned under the new text. Greedy checks, evaluations and
the weights a stage keeps are never guided. With ``guide_loop_guard`` each guided episode has its
own :class:`~icl_policy_node.core.loop_guard.LoopGuard`, so a guide that would loop (a greedy
stage-1 policy in a generated kitchen) tries something else on a view it has seen.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from icl_policy_node.core.feature_history import newest_frame
from icl_policy_node.core.loop_guard import LoopGuard, guard_rows
from icl_policy_node.training.dqn import DQNLearner


@dataclass(frozen=True)
class StageGuide:
    """The previous stage's frozen weights and texts, and where they hand over."""

    network: torch.nn.Module  # the previous stage's kept weights (eval mode, never trained)
    allowed: np.ndarray  # bool over the network's actions: the previous stage's own
    subtasks: int  # the previous stage's subtask count: the guide hands over once they are done
    text: torch.Tensor  # (plans of the stage, hidden): each plan's previous-stage text, encoded once
    view_dim: int  # features of one frame: a loop guard keys on the newest frame of a history stack

    def act(self, learner: DQNLearner, features: np.ndarray, plan_indices: list[int],
            guards: list[LoopGuard | None]) -> np.ndarray:
        """The guide's actions for N states of episodes of the stage's ``plan_indices``: greedy, or
        through the episode's loop guard where it has one."""
        q = learner.q_values_from_text(features, self.text[plan_indices], self.network)
        actions = np.where(self.allowed, q, -np.inf).argmax(axis=1)
        guard_rows(actions, guards, newest_frame(features, self.view_dim), q, np.flatnonzero(self.allowed).tolist())
        return actions

    def hands_over(self, info: dict[str, Any]) -> bool:
        """Whether a step's ``info`` says the previous stage's subtasks are all done."""
        return int(info.get("subtask_index", 0)) >= self.subtasks

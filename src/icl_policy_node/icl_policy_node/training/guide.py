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
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from icl_policy_node.core.checkpoint import load_checkpoint
from icl_policy_node.core.feature_history import newest_frame
from icl_policy_node.core.greedy import masked_argmax
from icl_policy_node.core.loop_guard import LoopGuard, guard_rows
from icl_policy_node.training.curriculum import Stage


@dataclass(frozen=True)
class StageGuide:
    """The previous stage's frozen weights and texts, and where they hand over."""

    network: torch.nn.Module  # the previous stage's kept weights (eval mode, never trained)
    allowed: np.ndarray  # bool over the network's actions: the previous stage's own
    subtasks: int  # the previous stage's subtask count: the guide hands over once they are done
    text: torch.Tensor  # (plans of the stage, hidden): each plan's previous-stage text, encoded once
    view_dim: int  # features of one frame: a loop guard keys on the newest frame of a history stack

    @torch.inference_mode()
    def act(self, features: np.ndarray, plan_indices: list[int], guards: list[LoopGuard | None]) -> np.ndarray:
        """The guide's actions for N states of episodes of the stage's ``plan_indices``: greedy, or
        through the episode's loop guard where it has one."""
        image = torch.from_numpy(features).to(self.text.device)
        q = self.network.q_from_text(image, self.text[plan_indices]).cpu().numpy()
        actions = masked_argmax(q, self.allowed)
        guard_rows(actions, guards, newest_frame(features, self.view_dim), q, np.flatnonzero(self.allowed).tolist())
        return actions

    def hands_over(self, info: dict[str, Any]) -> bool:
        """Whether a step's ``info`` says the previous stage's subtasks are all done."""
        return int(info.get("subtask_index", 0)) >= self.subtasks


def load_stage_guide(checkpoint_dir: Path, previous: Stage, tokens: np.ndarray,
                     q_network: Callable[[int], torch.nn.Module], device: torch.device, view_dim: int) -> StageGuide:
    """The guide from the ``previous`` stage's checkpoint in ``checkpoint_dir``: its weights in a fresh
    ``q_network(n_actions)``, its own actions allowed, handing over once its subtasks are done,
    reading ``tokens`` (row i: the previous stage's text of the stage's plan i, since plan i of every
    stage is the first subtasks of the same instruction), encoded once: the guide is frozen."""
    checkpoint = load_checkpoint(checkpoint_dir / f"{previous.name}.pt", map_location=device)
    network = q_network(checkpoint.n_actions)
    network.load_state_dict(checkpoint.model_state)
    network = network.to(device).eval()
    allowed = np.zeros(checkpoint.n_actions, dtype=bool)
    allowed[list(previous.action_ids)] = True
    with torch.inference_mode():
        text = network.text_features(torch.as_tensor(tokens, device=device))
    return StageGuide(network, allowed, previous.index + 1, text, view_dim)

"""Double DQN on the MDQN: Huber loss, gradient clipping, periodic target-network sync.

The discount is per transition (it comes with the n-step transitions of the replay buffer).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from icl_policy_node.config import OPTIMIZERS
from icl_policy_node.model import MultimodalQNetwork, make_target
from icl_policy_node.replay import Batch


class NonFiniteLossError(RuntimeError):
    """The TD loss became NaN or infinite; the update was not applied."""


def double_dqn_targets(rewards: torch.Tensor, discounts: torch.Tensor, next_q_online: torch.Tensor,
                       next_q_target: torch.Tensor) -> torch.Tensor:
    """y = r + discount * Q_target(s', argmax_a Q_online(s', a)); discount = gamma^n, or 0 if terminal."""
    best = next_q_online.argmax(dim=1, keepdim=True)
    return rewards + discounts * next_q_target.gather(1, best).squeeze(1)


def make_optimizer(name: str, parameters: Any, learning_rate: float) -> torch.optim.Optimizer:
    """RMSProp (the paper's) or Adam, in their fastest CPU implementations."""
    if name == "rmsprop":
        return torch.optim.RMSprop(parameters, lr=learning_rate, foreach=True)
    if name == "adam":
        return torch.optim.Adam(parameters, lr=learning_rate, fused=True)
    raise ValueError(f"unsupported optimizer {name!r}; supported: {', '.join(OPTIMIZERS)}")


class DQNLearner:
    """Owns the online and target networks and the optimizer; one :meth:`update` per minibatch."""

    def __init__(self, online: MultimodalQNetwork, optimizer: str = "rmsprop", learning_rate: float = 1e-4,
                 grad_clip: float = 10.0, target_sync_updates: int = 1000) -> None:
        self.online = online
        self.optimizer_name = optimizer
        self.learning_rate = learning_rate
        self.grad_clip = grad_clip
        self.target_sync_updates = target_sync_updates
        self.updates = 0
        self.target = make_target(online)
        self.optimizer = make_optimizer(optimizer, online.parameters(), learning_rate)

    def sync_target(self) -> None:
        """Copy the online weights into the target network."""
        self.target.load_state_dict(self.online.state_dict())

    def grow_actions(self, n_actions: int) -> None:
        """Grow both heads to ``n_actions`` (trained rows kept) and start a fresh optimizer; same size: no-op."""
        if n_actions == self.online.n_actions:
            return
        self.online.grow_actions(n_actions)
        self.target = make_target(self.online)
        self.optimizer = make_optimizer(self.optimizer_name, self.online.parameters(), self.learning_rate)

    def td_loss(self, batch: Batch) -> torch.Tensor:
        """Huber loss between Q(s, a) and the Double-DQN target (no gradient through the target)."""
        features = torch.from_numpy(batch.features)
        next_features = torch.from_numpy(batch.next_features)
        tokens = torch.from_numpy(batch.tokens)
        q_both = self.online(torch.cat([features, next_features]), torch.cat([tokens, tokens]))
        q, next_q_online = q_both[: len(features)], q_both[len(features):].detach()
        with torch.no_grad():
            targets = double_dqn_targets(torch.from_numpy(batch.rewards), torch.from_numpy(batch.discounts),
                                         next_q_online, self.target(next_features, tokens))
        chosen = q.gather(1, torch.from_numpy(batch.actions).unsqueeze(1)).squeeze(1)
        return F.smooth_l1_loss(chosen, targets)

    def update(self, batch: Batch) -> float:
        """One gradient step on ``batch``; returns the loss. A non-finite loss raises, changing nothing."""
        loss = self.td_loss(batch)
        value = float(loss.item())
        if not math.isfinite(value):
            raise NonFiniteLossError(f"TD loss is {value} at update {self.updates}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.online.parameters(), self.grad_clip)
        self.optimizer.step()
        self.updates += 1
        if self.updates % self.target_sync_updates == 0:
            self.sync_target()
        return value

    @torch.no_grad()
    def q_values(self, features: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        """Q-values (N x n_actions) of the online network."""
        return self.online(torch.from_numpy(features), torch.from_numpy(tokens)).numpy()

    def act(self, features: np.ndarray, tokens: np.ndarray, epsilon: float, rng: np.random.Generator) -> np.ndarray:
        """Epsilon-greedy actions for N states."""
        greedy = self.q_values(features, tokens).argmax(axis=1)
        explore = rng.random(len(greedy)) < epsilon
        return np.where(explore, rng.integers(0, self.online.n_actions, size=len(greedy)), greedy)

    def state_dict(self) -> dict[str, Any]:
        """Online, target and optimizer state plus the update count (for checkpoints and resume)."""
        return {"online": self.online.state_dict(), "target": self.target.state_dict(),
                "optimizer": self.optimizer.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output (the heads must already have the saved action count)."""
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])

"""Double DQN on the MDQN: Huber loss, gradient clipping, a target network that is either synced
every ``target_sync_updates`` updates or Polyak-averaged after every update (``target_tau`` > 0),
optionally advantage learning's target (``advantage_alpha`` > 0).

The discount is per transition (it comes with the n-step transitions of the replay buffer). The
networks live on ``device``; minibatches come as numpy arrays and are moved there per update.
With ``bf16`` the update's forward passes run under bfloat16 autocast (AMX/tensor-core matrix
multiplies; weights, gradients, optimizer state and the loss stay float32) where the device
computes bfloat16 natively (:func:`~icl_policy_node.core.devices.native_bfloat16`), in float32
elsewhere; acting is float32.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from icl_policy_node.core.devices import native_bfloat16
from icl_policy_node.core.train_config import OPTIMIZERS, TrainConfig
from icl_policy_node.core.model import MultimodalQNetwork, TextEncodings, make_target, split_distinct_states
from icl_policy_node.training.replay_buffer import Batch


class NonFiniteLossError(RuntimeError):
    """The TD loss became NaN or infinite; the update was not applied."""


def double_dqn_targets(rewards: torch.Tensor, discounts: torch.Tensor, next_q_online: torch.Tensor,
                       next_q_target: torch.Tensor) -> torch.Tensor:
    """y = r + discount * Q_target(s', argmax_a Q_online(s', a)); discount = gamma^n, or 0 if terminal."""
    best = next_q_online.argmax(dim=1, keepdim=True)
    return rewards + discounts * next_q_target.gather(1, best).squeeze(1)


def advantage_learning_targets(targets: torch.Tensor, q_target: torch.Tensor, actions: torch.Tensor,
                               alpha: float) -> torch.Tensor:
    """Advantage learning's target (Bellemare et al. 2016, "Increasing the Action Gap"):
    y - alpha * (max_b Q_target(s, b) - Q_target(s, a)), with ``q_target`` masked to the allowed
    actions (-inf elsewhere). A taken action that is not the best gets a lower target, so the gap
    between the best action and the others grows."""
    taken = q_target.gather(1, actions.unsqueeze(1)).squeeze(1)
    return targets - alpha * (q_target.max(dim=1).values - taken)


def polyak_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * online, parameter by parameter (tau = 1 copies)."""
    with torch.no_grad():
        for target_parameter, online_parameter in zip(target.parameters(), online.parameters()):
            target_parameter.lerp_(online_parameter, tau)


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
                 grad_clip: float = 10.0, target_sync_updates: int = 1000, *, target_tau: float = 0.0,
                 device: torch.device | str = "cpu", bf16: bool = False, advantage_alpha: float = 0.0) -> None:
        self.device = torch.device(device)
        self.online = online.to(self.device)
        self.optimizer_name = optimizer
        self.learning_rate = learning_rate
        self.grad_clip = grad_clip
        self.target_sync_updates = target_sync_updates
        self.target_tau = target_tau
        self.advantage_alpha = advantage_alpha
        self.bf16 = bf16 and native_bfloat16(self.device)  # autocast where it is fast, never emulated
        self.updates = 0
        self.target = make_target(online)
        self.optimizer = make_optimizer(optimizer, online.parameters(), learning_rate)
        self.allowed = torch.ones(online.n_actions, dtype=torch.bool, device=self.device)
        #: the instructions the online and the target network acted on, until their weights change
        self._online_texts = TextEncodings(self.online)
        self._target_texts = TextEncodings(self.target)

    @classmethod
    def from_config(cls, online: MultimodalQNetwork, config: TrainConfig, device: torch.device) -> "DQNLearner":
        """A learner of ``online`` as a run's config sets it up."""
        optimisation, dqn = config.optimisation, config.dqn
        return cls(online, optimisation.optimizer, optimisation.learning_rate, optimisation.grad_clip,
                   dqn.target_sync_updates, target_tau=dqn.target_tau, device=device, bf16=optimisation.bf16_updates,
                   advantage_alpha=dqn.advantage_alpha)

    @property
    def precision(self) -> str:
        """What the update's forward passes run in: ``bfloat16`` (where ``bf16`` found it native) or ``float32``."""
        return "bfloat16" if self.bf16 else "float32"

    def allow_actions(self, action_ids: tuple[int, ...]) -> None:
        """Act, explore and bootstrap only over ``action_ids`` of the head (a stage's own actions)."""
        allowed = torch.zeros(self.online.n_actions, dtype=torch.bool, device=self.device)
        allowed[list(action_ids)] = True
        self.allowed = allowed

    @property
    def allowed_ids(self) -> np.ndarray:
        """The ids of the allowed actions, ascending."""
        return np.flatnonzero(self.allowed.cpu().numpy())

    def sync_target(self) -> None:
        """Copy the online weights into the target network."""
        self.target.load_state_dict(self.online.state_dict())
        self._changed()

    def load_weights(self, model_state: dict[str, torch.Tensor]) -> None:
        """Load ``model_state`` into the online network and sync the target to it (kept weights)."""
        self.online.load_state_dict(model_state)
        self.sync_target()

    def _changed(self) -> None:
        """The online or target weights changed: forget the instruction encodings they gave."""
        self._online_texts.clear()
        self._target_texts.clear()

    def set_learning_rate(self, learning_rate: float) -> None:
        """Use ``learning_rate`` from the next update on (a schedule; a grown head's optimizer keeps it)."""
        self.learning_rate = learning_rate
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate

    def grow_actions(self, n_actions: int) -> None:
        """Grow both heads to ``n_actions`` (trained rows kept) and start a fresh optimizer; same size: no-op."""
        if n_actions == self.online.n_actions:
            return
        self.online.grow_actions(n_actions)
        self.target = make_target(self.online)
        self._target_texts = TextEncodings(self.target)
        self.optimizer = make_optimizer(self.optimizer_name, self.online.parameters(), self.learning_rate)
        self.allow_actions(tuple(range(n_actions)))
        self._changed()

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(array).to(self.device)

    def td_loss(self, batch: Batch) -> torch.Tensor:
        """Huber loss between Q(s, a) and the Double-DQN target (no gradient through the target).

        Each network runs once per distinct (state, instruction) of the minibatch's s and s'
        together (:func:`split_distinct_states`; a replayed minibatch repeats states, and the s' of
        one row is often the s of another), and its rows are gathered back: the same loss and
        gradient at a fraction of the matrix work. Only the states that appear as an s get an
        autograd graph; the online network's other rows run without one, and the target runs
        once over the pairs of s' (and, with advantage learning, those of s too). s and s' share
        the instruction, so each network encodes it once.
        """
        features, next_features, tokens = map(self._tensor, (batch.features, batch.next_features, batch.tokens))
        both, size = torch.cat([features, next_features]), len(tokens)
        rows, graph_rows, next_from, position = split_distinct_states(both, tokens)
        states, texts = both[rows], rows % size  # a row of s or s' reads the instruction of its transition
        target_from = 0 if self.advantage_alpha > 0 else next_from  # the pairs the target is needed on
        with torch.autocast(self.device.type, torch.bfloat16, enabled=self.bf16):
            text = self.online.text_features(tokens)
            q_graph = self.online.q_from_text(states[:graph_rows], text[texts[:graph_rows]])
            with torch.no_grad():
                q_online = torch.cat([q_graph.detach(), self.online.q_from_text(states[graph_rows:],
                                                                                text[texts[graph_rows:]])])
                q_target = self.target.q_from_text(states[target_from:],
                                                   self.target.text_features(tokens)[texts[target_from:]])
        q, next_q_online = q_graph[position[:size]], q_online[position[size:]]
        next_q_online = next_q_online.float().masked_fill(~self.allowed, -math.inf)
        targets = double_dqn_targets(self._tensor(batch.rewards), self._tensor(batch.discounts),
                                     next_q_online, q_target[position[size:] - target_from].float())
        actions = self._tensor(batch.actions)
        if self.advantage_alpha > 0:
            targets = advantage_learning_targets(
                targets, q_target[position[:size]].float().masked_fill(~self.allowed, -math.inf), actions,
                self.advantage_alpha)
        chosen = q.float().gather(1, actions.unsqueeze(1)).squeeze(1)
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
        self._online_texts.clear()
        if self.target_tau > 0:
            polyak_update(self.target, self.online, self.target_tau)
            self._target_texts.clear()
        elif self.updates % self.target_sync_updates == 0:
            self.sync_target()
        return value

    @torch.inference_mode()
    def q_values(self, features: np.ndarray, tokens: np.ndarray, network: nn.Module | None = None) -> np.ndarray:
        """Q-values (N x n_actions) of ``network`` (default: the online one), in float32.

        Acting reads a handful of instructions over and over, so the learner's own networks encode
        each once until their weights change; any other network encodes them at every call."""
        network = network or self.online
        if network is self.online:
            text = self._online_texts.rows(tokens)
        elif network is self.target:
            text = self._target_texts.rows(tokens)
        else:
            text = network.text_features(self._tensor(tokens))
        return self.q_values_from_text(features, text, network)

    @torch.inference_mode()
    def q_values_from_text(self, features: np.ndarray, text: torch.Tensor,
                           network: nn.Module | None = None) -> np.ndarray:
        """Q-values (N x n_actions) of ``network`` (default: the online one) from image features
        and the instructions' encodings (``text_features``), in float32."""
        return (network or self.online).q_from_text(self._tensor(features), text).cpu().numpy()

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
        self._changed()


class NetworkActor:
    """One of a learner's networks as a rollout's actor, over the learner's allowed actions (the
    learner keeps its networks' instruction encodings while their weights do not change)."""

    def __init__(self, learner: DQNLearner, network: nn.Module) -> None:
        self.learner, self.network = learner, network
        self.allowed = learner.allowed.cpu().numpy()

    def q_values(self, features: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        """N x n_actions Q-values of the network."""
        return self.learner.q_values(features, tokens, self.network)

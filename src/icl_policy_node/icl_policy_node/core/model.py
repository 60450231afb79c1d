"""The Multimodal DQN (MDQN): frozen image features + instruction tokens -> one Q-value per action.

E_text = LSTM(GloVe embeddings of the tokens) (hidden 64); E_concat = [E_image, E_text];
three fully connected ReLU layers (640, 512, 256); a dueling head with one value output and one
advantage output per action (the paper's "3-5 policy outputs and a single value output"):
Q(s, a) = V(s) + A(s, a) - mean_a A(s, a). The head grows between curriculum stages
(:meth:`MultimodalQNetwork.grow_actions`), keeping the trained rows.
"""
from __future__ import annotations

import copy
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

PAD_ID = 0  # the vocabulary's padding id (icl_instruction_node.core.tokenizer.Vocabulary.PAD_ID)
#: Fixed random odd multipliers of :func:`unique_rows`' row hash (one per token position).
_HASH_MULTIPLIERS = torch.randint(0, 2**62, (64,), generator=torch.Generator().manual_seed(0)) * 2 + 1


class MultimodalQNetwork(nn.Module):
    """Q(features, tokens) for ``n_actions`` actions; see the module docstring for the layers."""

    def __init__(self, feature_dim: int, embedding_matrix: np.ndarray, n_actions: int,
                 lstm_hidden: int = 64, hidden_sizes: Sequence[int] = (640, 512, 256)) -> None:
        super().__init__()
        if embedding_matrix.ndim != 2 or embedding_matrix.shape[0] < 2:
            raise ValueError(f"embedding_matrix must be (vocabulary size >= 2, dim), got {embedding_matrix.shape}")
        if n_actions < 1 or feature_dim < 1:
            raise ValueError(f"n_actions and feature_dim must be >= 1, got {n_actions} and {feature_dim}")
        vocab_size, embedding_dim = embedding_matrix.shape
        self.embedding = nn.Embedding(vocab_size, embedding_dim, padding_idx=PAD_ID)
        with torch.no_grad():
            self.embedding.weight.copy_(torch.as_tensor(embedding_matrix, dtype=torch.float32))
        self.lstm = nn.LSTM(embedding_dim, lstm_hidden, batch_first=True)
        layers: list[nn.Module] = []
        width = feature_dim + lstm_hidden
        for size in hidden_sizes:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        self.trunk = nn.Sequential(*layers)
        self.value = nn.Linear(width, 1)
        self.advantage = nn.Linear(width, n_actions)

    @property
    def n_actions(self) -> int:
        """How many actions the head has now."""
        return self.advantage.out_features

    def encode_text(self, tokens: torch.Tensor) -> torch.Tensor:
        """E_text: the LSTM's last hidden state over the non-padding tokens (B x T int64 -> B x hidden).

        Always float32, even under (bfloat16) autocast: oneDNN has no bfloat16 LSTM on CPUs without
        AVX-512 BF16 / AMX (it fails to build the primitive), and the LSTM runs once per distinct
        instruction, so it costs next to nothing either way.
        """
        lengths = (tokens != PAD_ID).sum(dim=1).clamp(min=1).cpu()
        with torch.autocast(tokens.device.type, enabled=False):
            packed = pack_padded_sequence(self.embedding(tokens), lengths, batch_first=True, enforce_sorted=False)
            _, (hidden, _) = self.lstm(packed)
        return hidden[-1]

    def text_features(self, tokens: torch.Tensor) -> torch.Tensor:
        """E_text per row (B x T int64 -> B x hidden); instructions repeat a lot within a batch, so
        the LSTM runs once per distinct instruction."""
        unique_tokens, inverse = unique_rows(tokens)
        return self.encode_text(unique_tokens)[inverse]

    def q_from_text(self, features: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """Q-values (B x n_actions) from image features (B x D) and :meth:`text_features` (B x hidden).

        The dueling head runs in float32 even under (bfloat16) autocast: rounding Q itself to
        bfloat16 would cost ~0.1 at Q ~ 20, more than the step penalty that orders the actions.
        """
        hidden = self.trunk(torch.cat([features, text.to(features.dtype)], dim=1))
        with torch.autocast(hidden.device.type, enabled=False):
            hidden = hidden.float()
            advantage = self.advantage(hidden)
            return self.value(hidden) + advantage - advantage.mean(dim=1, keepdim=True)

    def forward(self, features: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """Q-values (B x n_actions) for image features (B x D float) and tokens (B x T int64)."""
        return self.q_from_text(features, self.text_features(tokens))

    def grow_actions(self, n_actions: int) -> None:
        """Grow the advantage head to ``n_actions`` outputs, keeping the trained rows of the old ones."""
        old = self.advantage
        if n_actions < old.out_features:
            raise ValueError(f"the action head can only grow: has {old.out_features}, asked for {n_actions}")
        if n_actions == old.out_features:
            return
        grown = nn.Linear(old.in_features, n_actions).to(old.weight.device)
        with torch.no_grad():
            grown.weight[: old.out_features] = old.weight
            grown.bias[: old.out_features] = old.bias
        self.advantage = grown


def unique_rows(tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``torch.unique(tokens, dim=0, return_inverse=True)`` up to the order of the unique rows, ~11x
    faster (54 against 600 us for 512 rows): rows are hashed to one int64 each (exact: a hash
    collision falls back to ``unique(dim=0)``)."""
    if tokens.shape[1] > len(_HASH_MULTIPLIERS):
        return torch.unique(tokens, dim=0, return_inverse=True)
    multipliers = _HASH_MULTIPLIERS[: tokens.shape[1]].to(tokens.device)
    keys, inverse = torch.unique((tokens * multipliers).sum(dim=1), return_inverse=True)
    first = torch.empty(len(keys), dtype=torch.long, device=tokens.device).scatter_(
        0, inverse, torch.arange(len(tokens), device=tokens.device))
    unique = tokens[first]
    if not torch.equal(unique[inverse], tokens):
        return torch.unique(tokens, dim=0, return_inverse=True)
    return unique, inverse


def build_q_network(feature_dim: int, embedding_matrix: np.ndarray, n_actions: int,
                    lstm_hidden: int = 64, hidden_sizes: Sequence[int] = (640, 512, 256)) -> MultimodalQNetwork:
    """The one factory for online and target networks (same architecture, fresh weights)."""
    return MultimodalQNetwork(feature_dim, embedding_matrix, n_actions, lstm_hidden, tuple(hidden_sizes))


def make_target(online: MultimodalQNetwork) -> MultimodalQNetwork:
    """A target network: a copy of ``online`` without gradients (synced by the DQN learner)."""
    target = copy.deepcopy(online)
    for parameter in target.parameters():
        parameter.requires_grad_(False)
    return target.eval()

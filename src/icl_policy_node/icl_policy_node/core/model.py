"""The Multimodal DQN (MDQN): frozen image features + instruction tokens -> one Q-value per action.

E_text = LSTM(GloVe embeddings of the tokens) (hidden 64); E_concat = [E_image, E_text];
three fully connected ReLU layers (640, 512, 256); a dueling head with one value output and one
advantage output per action (the paper's "3-5 policy outputs and a single value output"):
Q(s, a) = V(s) + A(s, a) - mean_a A(s, a). The head grows between curriculum stages
(:meth:`MultimodalQNetwork.grow_actions`), keeping the trained rows.
"""
from __future__ import annotations

import copy
import functools
from collections import OrderedDict
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

PAD_ID = 0  # the vocabulary's padding id (icl_instruction_node.core.tokenizer.Vocabulary.PAD_ID)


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


class TextEncodings:
    """E_text of each distinct instruction (token row) under one network, kept until :meth:`clear`.

    Acting reads a handful of instructions over and over, and their encodings change only with the
    network's weights: a learner clears them on every weight change, a frozen policy never. With a
    ``bound`` only the newest that many rows are kept (a policy that reads anyone's texts).
    """

    def __init__(self, network: MultimodalQNetwork, bound: int | None = None) -> None:
        if bound is not None and bound < 1:
            raise ValueError(f"bound must be >= 1 or None, got {bound}")
        self.network = network
        self.bound = bound
        self._rows: OrderedDict[bytes, torch.Tensor] = OrderedDict()

    def __len__(self) -> int:
        return len(self._rows)

    def __contains__(self, row: np.ndarray) -> bool:
        return np.asarray(row, dtype=np.int64).tobytes() in self._rows

    @torch.inference_mode()
    def rows(self, tokens: np.ndarray) -> torch.Tensor:
        """E_text per row of ``tokens`` (N x T int64 -> N x hidden, on the network's device); each
        row not kept yet is encoded once, all of them in one LSTM call."""
        tokens = np.ascontiguousarray(tokens, dtype=np.int64)
        keys = [row.tobytes() for row in tokens]
        new = {key: row for key, row in zip(keys, tokens) if key not in self._rows}
        if new:
            device = next(self.network.parameters()).device
            encoded = self.network.encode_text(torch.from_numpy(np.stack(list(new.values()))).to(device))
            self._rows.update(zip(new, encoded))
        text = torch.stack([self._rows[key] for key in keys])
        if self.bound is not None:
            for key in keys:
                self._rows.move_to_end(key)
            while len(self._rows) > self.bound:
                self._rows.popitem(last=False)
        return text

    def clear(self) -> None:
        """Forget every encoding (the network's weights changed)."""
        self._rows.clear()


@functools.lru_cache(maxsize=16)
def _hash_multipliers(width: int, device: torch.device) -> torch.Tensor:
    """Fixed random odd int64 multipliers of :func:`distinct_rows`' row hash, one per column."""
    generator = torch.Generator().manual_seed(0)
    return (torch.randint(0, 2**62, (width,), generator=generator) * 2 + 1).to(device)


def _first_rows(inverse: torch.Tensor, n_distinct: int) -> torch.Tensor:
    """For each distinct row, the index of one row that has it (the last, as ``scatter_`` keeps)."""
    first = torch.empty(n_distinct, dtype=torch.long, device=inverse.device)
    return first.scatter_(0, inverse, torch.arange(len(inverse), device=inverse.device))


def distinct_rows(rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(first, inverse)`` of the rows of ``rows`` (B x W int64): ``rows[first]`` holds each
    distinct row once and ``rows[first][inverse]`` equals ``rows``.

    Like ``torch.unique(rows, dim=0, return_inverse=True)`` up to the order of the distinct rows,
    ~11x faster (54 against 600 us for 512 rows of 16): each row is hashed to one int64, and a hash
    collision (checked exactly) falls back to ``unique(dim=0)``.
    """
    keys = (rows * _hash_multipliers(rows.shape[1], rows.device)).sum(dim=1)
    distinct, inverse = torch.unique(keys, return_inverse=True)
    first = _first_rows(inverse, len(distinct))
    if not torch.equal(rows[first][inverse], rows):
        distinct, inverse = torch.unique(rows, dim=0, return_inverse=True)
        first = _first_rows(inverse, len(distinct))
    return first, inverse


def unique_rows(tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The distinct rows of ``tokens`` (B x T int64) and each row's index among them (:func:`distinct_rows`)."""
    first, inverse = distinct_rows(tokens)
    return tokens[first], inverse


def distinct_states(features: torch.Tensor, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`distinct_rows` of (image features, instruction) pairs, compared bit for bit: replayed
    minibatches repeat states a lot (the kitchen is a grid), and each distinct one needs one forward."""
    bits = features.float().contiguous().view(torch.int32).to(torch.int64)
    return distinct_rows(torch.cat([bits, tokens], dim=1))


def split_distinct_states(states: torch.Tensor,
                          tokens: torch.Tensor) -> tuple[torch.Tensor, int, int, torch.Tensor]:
    """The distinct (state, instruction) pairs of a minibatch's s and s' together, ordered: those
    only in s, those in both, those only in s'.

    ``states`` is s (B x D) stacked on s' (B x D); both halves share ``tokens`` (B x T). Returns
    ``(rows, graph_rows, next_from, position)``: ``states[rows]`` holds each distinct pair once;
    the first ``graph_rows`` of them are the pairs of s (those an update needs an autograd graph
    for), those from ``next_from`` on the pairs of s'; row i of ``states`` is pair ``position[i]``.
    """
    size = len(tokens)
    first, inverse = distinct_states(states, torch.cat([tokens, tokens]))
    in_s = torch.zeros(len(first), dtype=torch.bool, device=states.device)
    in_next = torch.zeros_like(in_s)
    in_s[inverse[:size]] = True
    in_next[inverse[size:]] = True
    groups = (in_s & ~in_next, in_s & in_next, ~in_s)
    order = torch.cat([torch.nonzero(group).squeeze(1) for group in groups])
    position = torch.empty_like(order)
    position[order] = torch.arange(len(order), device=states.device)
    return first[order], int(in_s.sum()), int(groups[0].sum()), position[inverse]


#: Most weights an MDQN may have: 20 M float32 are 80 MB, and training keeps four times that (the
#: target and Adam's two moments). A config or checkpoint asking for more is refused before anything
#: is allocated.
MAX_WEIGHTS = 20_000_000


class ModelSizeError(ValueError):
    """An MDQN that would not fit the machine; the message says how large it would be."""


def weight_count(feature_dim: int, vocab_size: int, embedding_dim: int, n_actions: int, lstm_hidden: int,
                 hidden_sizes: Sequence[int]) -> int:
    """The number of weights of the MDQN of these sizes (what :func:`build_q_network` would make)."""
    count = vocab_size * embedding_dim + 4 * lstm_hidden * (embedding_dim + lstm_hidden + 2)
    width = feature_dim + lstm_hidden
    for size in hidden_sizes:
        count, width = count + (width + 1) * size, size
    return count + (width + 1) * (1 + n_actions)


def check_model_size(feature_dim: int, vocab_size: int, embedding_dim: int, n_actions: int, lstm_hidden: int,
                     hidden_sizes: Sequence[int]) -> None:
    """A :class:`ModelSizeError` for an MDQN of more than :data:`MAX_WEIGHTS` weights."""
    count = weight_count(feature_dim, vocab_size, embedding_dim, n_actions, lstm_hidden, hidden_sizes)
    if count > MAX_WEIGHTS:
        raise ModelSizeError(f"an MDQN of {count:,} weights (lstm_hidden {lstm_hidden}, hidden_sizes "
                             f"{tuple(hidden_sizes)!r:.80}, {feature_dim} image features); at most {MAX_WEIGHTS:,}")


def build_q_network(feature_dim: int, embedding_matrix: np.ndarray, n_actions: int,
                    lstm_hidden: int = 64, hidden_sizes: Sequence[int] = (640, 512, 256)) -> MultimodalQNetwork:
    """The one factory for online and target networks (same architecture, fresh weights); one larger
    than :data:`MAX_WEIGHTS` is a :class:`ModelSizeError`, before anything is allocated."""
    if embedding_matrix.ndim == 2:  # a bad shape is the network's own clear error
        check_model_size(feature_dim, embedding_matrix.shape[0], embedding_matrix.shape[1], n_actions, lstm_hidden,
                         hidden_sizes)
    return MultimodalQNetwork(feature_dim, embedding_matrix, n_actions, lstm_hidden, tuple(hidden_sizes))


def make_target(online: MultimodalQNetwork) -> MultimodalQNetwork:
    """A target network: a copy of ``online`` without gradients (synced by the DQN learner)."""
    target = copy.deepcopy(online)
    for parameter in target.parameters():
        parameter.requires_grad_(False)
    return target.eval()

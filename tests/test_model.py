"""The MDQN: shapes, dueling head, head growth keeping trained rows, the shared factory."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from icl_policy_node.core.model import PAD_ID, TextEncodings, build_q_network, make_target

FEATURE_DIM = 12


@pytest.fixture
def embedding() -> np.ndarray:
    return np.random.default_rng(0).normal(size=(20, 50)).astype(np.float32)


def tokens(batch: int, length: int = 6) -> torch.Tensor:
    generator = torch.Generator().manual_seed(0)
    ids = torch.randint(2, 20, (batch, length), generator=generator)
    ids[:, 4:] = PAD_ID
    return ids


def test_layers_follow_the_paper(embedding: np.ndarray) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 3)
    linear = [m for m in net.trunk if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linear] == [640, 512, 256]
    assert linear[0].in_features == FEATURE_DIM + 64
    assert net.lstm.hidden_size == 64
    assert net.value.out_features == 1 and net.advantage.out_features == 3
    np.testing.assert_allclose(net.embedding.weight.detach().numpy(), embedding)


def test_q_values_have_one_column_per_action(embedding: np.ndarray) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 4)
    q = net(torch.randn(7, FEATURE_DIM), tokens(7))
    assert q.shape == (7, 4)
    assert torch.isfinite(q).all()


def test_dueling_head_combines_value_and_mean_centred_advantage(embedding: np.ndarray) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 3)
    features, ids = torch.randn(5, FEATURE_DIM), tokens(5)
    hidden = net.trunk(torch.cat([features, net.encode_text(ids)], dim=1))
    advantage = net.advantage(hidden)
    expected = net.value(hidden) + advantage - advantage.mean(dim=1, keepdim=True)
    torch.testing.assert_close(net(features, ids), expected)


def test_text_encoding_ignores_padding(embedding: np.ndarray) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 3)
    short = torch.tensor([[3, 4, 5, PAD_ID, PAD_ID]])
    longer_padding = torch.tensor([[3, 4, 5, PAD_ID, PAD_ID, PAD_ID, PAD_ID]])
    torch.testing.assert_close(net.encode_text(short), net.encode_text(longer_padding))
    assert not torch.allclose(net.encode_text(short), net.encode_text(torch.tensor([[3, 4, 6, PAD_ID, PAD_ID]])))


def test_growing_the_head_keeps_the_trained_rows(embedding: np.ndarray) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 3)
    old_weight = net.advantage.weight.detach().clone()
    old_bias = net.advantage.bias.detach().clone()
    features, ids = torch.randn(6, FEATURE_DIM), tokens(6)
    old_q = net(features, ids).detach()
    net.grow_actions(5)
    assert net.n_actions == 5
    torch.testing.assert_close(net.advantage.weight[:3].detach(), old_weight)
    torch.testing.assert_close(net.advantage.bias[:3].detach(), old_bias)
    new_q = net(features, ids).detach()
    assert new_q.shape == (6, 5)
    # the mean over actions changed, but the order of the old actions did not
    differences = new_q[:, :3] - old_q
    torch.testing.assert_close(differences, differences[:, :1].expand(-1, 3))
    assert torch.equal(new_q[:, :3].argmax(dim=1), old_q.argmax(dim=1))


def test_head_cannot_shrink(embedding: np.ndarray) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 4)
    with pytest.raises(ValueError, match="only grow: has 4, asked for 3"):
        net.grow_actions(3)


def test_online_and_target_come_from_one_factory(embedding: np.ndarray) -> None:
    online = build_q_network(FEATURE_DIM, embedding, 3)
    target = make_target(online)
    features, ids = torch.randn(4, FEATURE_DIM), tokens(4)
    torch.testing.assert_close(online(features, ids), target(features, ids))
    assert not any(p.requires_grad for p in target.parameters())
    assert type(target) is type(online)


def test_bad_shapes_are_clear_errors(embedding: np.ndarray) -> None:
    with pytest.raises(ValueError, match="n_actions and feature_dim must be >= 1"):
        build_q_network(FEATURE_DIM, embedding, 0)
    with pytest.raises(ValueError, match="embedding_matrix must be"):
        build_q_network(FEATURE_DIM, np.zeros(5, dtype=np.float32), 3)


def test_unique_rows_matches_torch_unique(monkeypatch: pytest.MonkeyPatch) -> None:
    from icl_policy_node.core import model

    ids = tokens(3)[torch.tensor([2, 0, 0, 1, 2, 2, 1])]
    unique, inverse = model.unique_rows(ids)
    assert torch.equal(unique[inverse], ids) and len(unique) == 3
    expected, _ = torch.unique(ids, dim=0, return_inverse=True)
    assert sorted(map(tuple, unique.tolist())) == sorted(map(tuple, expected.tolist()))
    # a hash collision (all multipliers equal here, so permuted rows collide) falls back to unique(dim=0)
    monkeypatch.setattr(model, "_hash_multipliers", lambda width, device: torch.ones(width, dtype=torch.long))
    swapped = torch.tensor([[3, 5, 0], [5, 3, 0], [3, 5, 0]])
    unique, inverse = model.unique_rows(swapped)
    assert torch.equal(unique[inverse], swapped) and len(unique) == 2


def test_distinct_states_compare_features_bit_for_bit_and_the_instruction_too() -> None:
    from icl_policy_node.core.model import distinct_states

    features = torch.tensor([[0.5, 1.0], [0.5, 1.0], [0.5, 1.0 + 2**-20], [0.5, 1.0], [0.5, 1.0]])
    ids = torch.tensor([[1, 2], [1, 2], [1, 2], [3, 0], [1, 2]])
    first, inverse = distinct_states(features, ids)
    assert len(first) == 3  # a nearly equal feature and another instruction are other states
    assert torch.equal(features[first][inverse], features) and torch.equal(ids[first][inverse], ids)
    assert inverse[0] == inverse[1] == inverse[4] and len({int(inverse[0]), int(inverse[2]), int(inverse[3])}) == 3


def test_split_distinct_states_orders_s_only_both_next_only_and_maps_every_row() -> None:
    from icl_policy_node.core.model import split_distinct_states

    # s: a, b, a; s': b, b, c; rows 0 and 2 share an instruction, row 1 has another, so s' row 1
    # (b, row 1's instruction) is s row 1's pair, and s' row 0 (b, row 0's) is a pair of its own
    a, b, c = [0.0, 1.0], [2.0, 3.0], [4.0, 5.0]
    states, ids = torch.tensor([a, b, a, b, b, c]), torch.tensor([[1, 2], [3, 0], [1, 2]])
    rows, graph_rows, next_from, position = split_distinct_states(states, ids)
    assert graph_rows == 2 and len(rows) == 4
    assert next_from == 1 and position[0] == 0 and (position[3:] >= next_from).all()  # s only, both, s' only
    assert torch.equal(states[rows][position], states)  # every row is its distinct pair
    assert torch.equal(ids[rows % 3][position], torch.cat([ids, ids]))  # and reads its row's instruction
    assert set(position[:3].tolist()) == {0, 1}  # the pairs of s come first
    assert position[4] == position[1] and position[0] == position[2]
    assert position[3] >= 2 and position[5] >= 2 and position[3] != position[5]


def test_forward_is_text_features_then_q_from_text(embedding: np.ndarray) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 3)
    features, ids = torch.randn(5, FEATURE_DIM), tokens(5)
    torch.testing.assert_close(net(features, ids), net.q_from_text(features, net.text_features(ids)))
    torch.testing.assert_close(net.text_features(ids)[1], net.encode_text(ids[1:2])[0])


def test_text_encodings_encode_each_new_row_once_and_keep_the_newest_within_the_bound(
        embedding: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:
    net = build_q_network(FEATURE_DIM, embedding, 3)
    ids = tokens(4).numpy()
    rows = ids[[0, 1, 0, 2]]
    expected = net.text_features(torch.from_numpy(rows))
    encoded: list[int] = []
    honest = net.encode_text
    monkeypatch.setattr(net, "encode_text", lambda ids: encoded.append(len(ids)) or honest(ids))
    encodings = TextEncodings(net, bound=3)
    torch.testing.assert_close(encodings.rows(rows), expected)
    assert encoded == [3], "the three new rows in one LSTM call"
    encoded.clear()
    encodings.rows(ids[[2, 0]])
    assert encoded == [] and len(encodings) == 3
    encodings.rows(ids[[3]])  # a fourth row: the least recently read (row 1) goes
    assert encoded == [1] and len(encodings) == 3 and ids[1] not in encodings and ids[0] in encodings
    encodings.clear()
    assert len(encodings) == 0 and ids[0] not in encodings
    with pytest.raises(ValueError, match="bound"):
        TextEncodings(net, bound=0)

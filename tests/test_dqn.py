"""Double-DQN targets, the Huber TD update, target sync and Polyak averaging, bf16 updates, NaN
handling, epsilon-greedy."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from icl_policy_node.core.greedy import epsilon_greedy
from icl_policy_node.training.dqn import (DQNLearner, NetworkActor, NonFiniteLossError, advantage_learning_targets, double_dqn_targets,
                                          polyak_update)
from icl_policy_node.core.model import build_q_network
from icl_policy_node.training.replay_buffer import Batch

FEATURE_DIM = 8


def test_double_dqn_target_by_hand() -> None:
    rewards = torch.tensor([1.0, -0.05, 5.0])
    discounts = torch.tensor([0.9, 0.9**3, 0.0])  # one step, three steps (n-step), terminal
    next_q_online = torch.tensor([[0.1, 0.9, 0.3], [2.0, 1.0, 0.0], [0.0, 0.0, 7.0]])
    next_q_target = torch.tensor([[4.0, 2.0, 8.0], [3.0, 6.0, 1.0], [9.0, 9.0, 9.0]])
    # online picks actions 1, 0, 2; the target network values them: 2.0, 3.0, (terminal)
    expected = torch.tensor([1.0 + 0.9 * 2.0, -0.05 + 0.729 * 3.0, 5.0])
    torch.testing.assert_close(double_dqn_targets(rewards, discounts, next_q_online, next_q_target), expected)


def test_advantage_learning_target_by_hand() -> None:
    targets = torch.tensor([10.0, 10.0, 10.0])
    q_target = torch.tensor([[4.0, 2.0, -float("inf")], [3.0, 6.0, 1.0], [9.0, 9.0, 9.0]])  # action 2 not allowed in row 0
    actions = torch.tensor([1, 1, 0])
    # gaps to the best allowed action: 2.0, 0.0 (the best was taken), 0.0 (a tie)
    torch.testing.assert_close(advantage_learning_targets(targets, q_target, actions, 0.5),
                               torch.tensor([9.0, 10.0, 10.0]))


def test_advantage_learning_lowers_the_target_of_actions_the_target_network_ranks_below_the_best() -> None:
    batch = make_batch()
    plain, widened = make_learner(), make_learner(advantage_alpha=0.9)
    with torch.no_grad():
        features, tokens = torch.from_numpy(batch.features), torch.from_numpy(batch.tokens)
        q = plain.online(features, tokens).gather(1, torch.from_numpy(batch.actions)[:, None]).squeeze(1)
        gaps = plain.target(features, tokens)
        gaps = gaps.max(dim=1).values - gaps.gather(1, torch.from_numpy(batch.actions)[:, None]).squeeze(1)
        next_features = torch.from_numpy(batch.next_features)
        targets = double_dqn_targets(torch.from_numpy(batch.rewards), torch.from_numpy(batch.discounts),
                                     plain.online(next_features, tokens), plain.target(next_features, tokens))
    assert (gaps > 0).any()
    torch.testing.assert_close(plain.td_loss(batch), torch.nn.functional.huber_loss(q, targets, delta=1.0))
    torch.testing.assert_close(widened.td_loss(batch), torch.nn.functional.huber_loss(q, targets - 0.9 * gaps,
                                                                                      delta=1.0))


def make_learner(**kwargs: object) -> DQNLearner:
    torch.manual_seed(0)
    embedding = np.random.default_rng(0).normal(size=(10, 50)).astype(np.float32)
    return DQNLearner(build_q_network(FEATURE_DIM, embedding, 3), **kwargs)


def make_batch(size: int = 16, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(rng.normal(size=(size, FEATURE_DIM)).astype(np.float32), rng.integers(1, 10, (size, 5)),
                 rng.integers(0, 3, size), rng.normal(size=size).astype(np.float32),
                 rng.normal(size=(size, FEATURE_DIM)).astype(np.float32),
                 0.9 * (rng.random(size) < 0.7).astype(np.float32))


def test_loss_is_huber_of_the_double_dqn_error() -> None:
    learner = make_learner()
    batch = make_batch()
    with torch.no_grad():
        features, next_features = torch.from_numpy(batch.features), torch.from_numpy(batch.next_features)
        tokens = torch.from_numpy(batch.tokens)
        q = learner.online(features, tokens).gather(1, torch.from_numpy(batch.actions)[:, None]).squeeze(1)
        targets = double_dqn_targets(torch.from_numpy(batch.rewards), torch.from_numpy(batch.discounts),
                                     learner.online(next_features, tokens), learner.target(next_features, tokens))
        expected = torch.nn.functional.huber_loss(q, targets, delta=1.0)
    torch.testing.assert_close(learner.td_loss(batch), expected)



@pytest.mark.parametrize("alpha", [0.0, 0.9])
def test_repeated_states_give_the_row_by_row_loss_and_gradient(alpha: float) -> None:
    """A replayed minibatch repeats (state, instruction) pairs, and the s' of one row is the s of
    others; the update forwards each pair once and gathers, which must give the loss and every
    gradient of forwarding row by row (with advantage learning's target pass over s too)."""
    learner = make_learner(advantage_alpha=alpha)
    small = make_batch(size=6)
    pool = np.concatenate([small.features, small.next_features[:3]])  # s' drawn from s's states and 3 others
    picks = np.random.default_rng(1).integers(0, 6, 40)
    next_picks = np.random.default_rng(2).integers(0, 9, 40)
    tokens = small.tokens[picks]
    tokens[::5] = small.tokens[0]  # the same state under another instruction is another row
    batch = Batch(small.features[picks], tokens, np.random.default_rng(3).integers(0, 3, 40),
                  np.random.default_rng(4).normal(size=40).astype(np.float32), pool[next_picks],
                  small.discounts[picks])
    features, next_features, ids = (torch.from_numpy(a) for a in (batch.features, batch.next_features, batch.tokens))
    actions = torch.from_numpy(batch.actions)[:, None]
    q = torch.cat([learner.online(features[i:i + 1], ids[i:i + 1]) for i in range(40)])
    with torch.no_grad():
        next_online = torch.cat([learner.online(next_features[i:i + 1], ids[i:i + 1]) for i in range(40)])
        next_target = torch.cat([learner.target(next_features[i:i + 1], ids[i:i + 1]) for i in range(40)])
        q_target = torch.cat([learner.target(features[i:i + 1], ids[i:i + 1]) for i in range(40)])
    targets = double_dqn_targets(torch.from_numpy(batch.rewards), torch.from_numpy(batch.discounts), next_online,
                                 next_target)
    targets = targets - alpha * (q_target.max(dim=1).values - q_target.gather(1, actions).squeeze(1))
    expected = torch.nn.functional.huber_loss(q.gather(1, actions).squeeze(1), targets)
    expected.backward()
    expected_grads = [p.grad.clone() for p in learner.online.parameters()]
    learner.online.zero_grad()
    loss = learner.td_loss(batch)
    loss.backward()
    torch.testing.assert_close(loss, expected)
    for parameter, grad in zip(learner.online.parameters(), expected_grads):
        torch.testing.assert_close(parameter.grad, grad)


def test_acting_encodes_an_instruction_once_until_the_weights_change(monkeypatch: pytest.MonkeyPatch) -> None:
    """q_values keeps the learner's networks' instruction encodings between weight changes (an
    update, a target sync, loaded weights, a grown head), and always equals the plain forward."""
    learner, batch = make_learner(optimizer="adam", learning_rate=1e-2, target_tau=0.5), make_batch()
    features, tokens = batch.features[:4], batch.tokens[[0, 1, 0, 1]]
    encoded: list[int] = []
    honest = type(learner.online).encode_text
    monkeypatch.setattr(type(learner.online), "encode_text",
                        lambda network, ids: encoded.append(len(ids)) or honest(network, ids))

    def plain(network: torch.nn.Module) -> np.ndarray:
        with torch.no_grad():
            return network(torch.from_numpy(features), torch.from_numpy(tokens)).numpy()

    for change in (lambda: None, lambda: learner.update(batch), learner.sync_target,
                   lambda: learner.load_weights(make_learner().online.state_dict()),
                   lambda: learner.grow_actions(learner.online.n_actions + 1)):
        change()
        expected = [plain(network) for network in (learner.online, learner.target)]
        encoded.clear()
        for network, q in zip((learner.online, learner.target), expected):
            for _ in range(2):
                np.testing.assert_allclose(learner.q_values(features, tokens, network), q, rtol=1e-5, atol=1e-6)
        assert encoded == [2, 2], "each network encodes the two distinct instructions once"
    hard = make_learner(optimizer="adam", learning_rate=1e-2, target_sync_updates=2)  # a hard target
    monkeypatch.setattr(type(hard.online), "encode_text",
                        lambda network, ids: encoded.append((network is hard.target, len(ids))) or honest(network, ids))
    for update in range(1, 4):
        hard.update(batch)
        expected = [plain(network) for network in (hard.online, hard.target)]
        encoded.clear()
        for network, q in zip((hard.online, hard.target), expected):
            np.testing.assert_allclose(hard.q_values(features, tokens, network), q, rtol=1e-5, atol=1e-6)
        synced = update % 2 == 0
        # the online network re-encodes after every update, the hard target only after a sync (and
        # the first time it acts)
        assert encoded == [(False, 2)] + ([(True, 2)] if synced or update == 1 else []), (update, encoded)

@pytest.mark.slow
def test_updates_fit_a_fixed_batch_and_sync_the_target() -> None:
    learner = make_learner(optimizer="adam", learning_rate=1e-3, target_sync_updates=5)
    batch = make_batch()
    first = learner.update(batch)
    for _ in range(3):
        learner.update(batch)
    online_weight = learner.online.value.weight.detach().clone()
    assert not torch.equal(learner.target.value.weight, online_weight)
    learner.update(batch)  # the 5th update syncs
    assert learner.updates == 5
    torch.testing.assert_close(learner.target.value.weight, learner.online.value.weight)
    for _ in range(60):
        last = learner.update(batch)
    assert last < 0.5 * first


def gradient_norm(learner: DQNLearner) -> float:
    return float(torch.sqrt(sum((p.grad ** 2).sum() for p in learner.online.parameters() if p.grad is not None)))


def test_gradients_are_clipped() -> None:
    batch = make_batch()
    unclipped = make_learner(grad_clip=1e9)
    unclipped.update(batch)
    assert gradient_norm(unclipped) > 0.05
    clipped = make_learner(grad_clip=0.05)
    clipped.update(batch)  # the gradient left on the parameters is the clipped one
    assert gradient_norm(clipped) == pytest.approx(0.05, rel=1e-3)


def test_nan_loss_raises_and_changes_nothing() -> None:
    learner = make_learner()
    batch = make_batch()
    poisoned = Batch(batch.features, batch.tokens, batch.actions, np.full_like(batch.rewards, np.nan),
                     batch.next_features, batch.discounts)
    before = {k: v.clone() for k, v in learner.online.state_dict().items()}
    with pytest.raises(NonFiniteLossError, match="TD loss is nan"):
        learner.update(poisoned)
    for key, value in learner.online.state_dict().items():
        assert torch.equal(value, before[key])
    assert learner.updates == 0


def test_growing_keeps_online_and_target_in_step() -> None:
    learner = make_learner()
    learner.grow_actions(5)
    assert learner.online.n_actions == learner.target.n_actions == 5
    batch = make_batch()
    learner.update(Batch(batch.features, batch.tokens, np.full_like(batch.actions, 4), batch.rewards,
                         batch.next_features, batch.discounts))


def act(learner: DQNLearner, features: np.ndarray, tokens: np.ndarray, epsilon: object,
        rng: np.random.Generator) -> np.ndarray:
    """Epsilon-greedy actions of the learner's online network over its allowed actions, as a rollout acts."""
    actor = NetworkActor(learner, learner.online)
    return epsilon_greedy(actor.q_values(features, tokens), actor.allowed, epsilon, rng)


def test_epsilon_greedy() -> None:
    learner = make_learner()
    batch = make_batch(200)
    greedy = learner.q_values(batch.features, batch.tokens).argmax(axis=1)
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(act(learner, batch.features, batch.tokens, 0.0, rng), greedy)
    random_actions = act(learner, batch.features, batch.tokens, 1.0, rng)
    assert set(random_actions.tolist()) == {0, 1, 2}
    assert (random_actions != greedy).mean() > 0.4
    per_row = act(learner, batch.features, batch.tokens, np.where(np.arange(200) < 100, 0.0, 1.0), rng)
    np.testing.assert_array_equal(per_row[:100], greedy[:100])  # epsilon 0 rows stay greedy
    assert (per_row[100:] != greedy[100:]).mean() > 0.4



def test_masked_actions_are_never_taken_nor_bootstrapped() -> None:
    learner = make_learner()
    learner.grow_actions(5)
    learner.allow_actions((0, 1, 2, 4))  # a stage whose head has 5 rows but no use for action 3
    batch = make_batch(200)
    q = learner.q_values(batch.features, batch.tokens)
    q[:, 3] = -np.inf
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(act(learner, batch.features, batch.tokens, 0.0, rng), q.argmax(axis=1))
    assert set(act(learner, batch.features, batch.tokens, 1.0, rng).tolist()) == {0, 1, 2, 4}
    with torch.no_grad():  # make action 3 the best next action by far: the target must not use it
        learner.online.advantage.bias[3] += 1e6
        learner.target.advantage.bias[3] += 1e6
        next_features, tokens = torch.from_numpy(batch.next_features), torch.from_numpy(batch.tokens)
        next_q = learner.online(next_features, tokens)
        next_q[:, 3] = -torch.inf
        targets = double_dqn_targets(torch.from_numpy(batch.rewards), torch.from_numpy(batch.discounts),
                                     next_q, learner.target(next_features, tokens))
        q_taken = learner.online(torch.from_numpy(batch.features), tokens).gather(
            1, torch.from_numpy(batch.actions)[:, None]).squeeze(1)
    torch.testing.assert_close(learner.td_loss(batch), torch.nn.functional.huber_loss(q_taken, targets, delta=1.0))
    assert learner.td_loss(batch).item() < 1e5  # a bootstrap through action 3 would be ~1e6


def test_state_dict_round_trip() -> None:
    learner = make_learner(optimizer="adam")
    learner.update(make_batch())
    copy = make_learner(optimizer="adam")
    copy.load_state_dict(learner.state_dict())
    batch = make_batch(seed=1)
    assert copy.updates == 1
    assert learner.update(batch) == pytest.approx(copy.update(batch))


def test_polyak_update_by_hand() -> None:
    target, online = torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)
    with torch.no_grad():
        target.weight.copy_(torch.tensor([[1.0, 2.0]]))
        target.bias.fill_(4.0)
        online.weight.copy_(torch.tensor([[3.0, 0.0]]))
        online.bias.fill_(0.0)
    polyak_update(target, online, 0.25)  # 0.75 * target + 0.25 * online
    torch.testing.assert_close(target.weight, torch.tensor([[1.5, 1.5]]))
    torch.testing.assert_close(target.bias, torch.tensor([3.0]))
    polyak_update(target, online, 1.0)
    torch.testing.assert_close(target.weight, online.weight)


def test_polyak_target_follows_every_update_and_never_hard_syncs() -> None:
    learner = make_learner(optimizer="adam", learning_rate=1e-3, target_sync_updates=1, target_tau=0.1)
    batch = make_batch()
    before = learner.target.value.weight.detach().clone()
    learner.update(batch)  # online moved; target = 0.9 * old target + 0.1 * new online
    expected = 0.9 * before + 0.1 * learner.online.value.weight.detach()
    torch.testing.assert_close(learner.target.value.weight, expected)
    assert not torch.equal(learner.target.value.weight, learner.online.value.weight)


def test_bf16_updates_give_nearly_the_float32_loss_and_float32_weights(monkeypatch: pytest.MonkeyPatch) -> None:
    from icl_policy_node.training import dqn as dqn_module

    # as on a CPU with AMX / AVX-512 BF16 (elsewhere autocast is emulated, but gives the same numbers):
    # the instruction LSTM, which oneDNN cannot run in bfloat16 on AVX2-only CPUs, stays float32
    monkeypatch.setattr(dqn_module, "native_bfloat16", lambda device: True)
    batch = make_batch(64)
    exact = make_learner().td_loss(batch)
    learner = make_learner(bf16=True)
    assert learner.bf16
    approximate = learner.td_loss(batch)
    assert approximate.dtype == torch.float32
    assert approximate.item() != exact.item()  # it did run in bfloat16
    assert approximate.item() == pytest.approx(exact.item(), rel=0.05)
    learner.update(batch)
    assert all(p.dtype == torch.float32 for p in learner.online.parameters())


def test_bf16_updates_run_in_float32_where_the_device_has_no_native_bfloat16(monkeypatch: pytest.MonkeyPatch) -> None:
    from icl_policy_node.training import dqn as dqn_module

    monkeypatch.setattr(dqn_module, "native_bfloat16", lambda device: False)  # an AVX2-only CPU: 8x slower
    batch = make_batch(64)
    learner = make_learner(bf16=True)
    assert not learner.bf16
    assert learner.td_loss(batch).item() == make_learner().td_loss(batch).item()  # exactly float32


def test_the_mdqn_runs_under_bfloat16_autocast_on_any_cpu() -> None:
    learner = make_learner()
    features = torch.randn(4, FEATURE_DIM)
    tokens = torch.tensor([[1, 2, 3, 0, 0], [4, 5, 0, 0, 0], [1, 2, 3, 0, 0], [6, 7, 8, 9, 2]])
    exact = learner.online(features, tokens)
    with torch.autocast("cpu", torch.bfloat16):
        approximate = learner.online(features, tokens)
    assert approximate.dtype == torch.float32
    torch.testing.assert_close(approximate, exact, rtol=0.05, atol=0.05)

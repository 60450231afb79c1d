"""The greedy policy of a checkpoint: raw image + plan -> (action, Q-values)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction
from icl_policy_node.core.checkpoint import CheckpointError, save_checkpoint
from icl_policy_node.core.policy import Policy
from test_checkpoint import make_checkpoint


@pytest.fixture
def policy_path(tmp_path: Path) -> Path:
    return save_checkpoint(tmp_path / "model.pt", make_checkpoint(n_actions=5))


def camera_image(seed: int = 0, size: int = 64) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)


def test_act_runs_encoder_then_q_network(policy_path: Path) -> None:
    policy = Policy.from_checkpoint(policy_path)
    image = camera_image()
    action, q_values = policy.act(image, parse_instruction("find the bread"))
    assert len(q_values) == 3 and action in (0, 1, 2)
    assert action == int(np.argmax(q_values))
    with torch.no_grad():
        features = torch.from_numpy(policy.encoder.encode(image[None]))
        tokens = torch.from_numpy(policy.vocabulary.encode("find the bread", policy.config.model.max_tokens)[None])
        expected = policy.network(features, tokens)[0, :3]
    np.testing.assert_allclose(q_values, expected.numpy(), rtol=1e-5)


def test_stage_decides_how_many_actions_are_allowed(policy_path: Path) -> None:
    policy = Policy.from_checkpoint(policy_path)
    image = camera_image(1)
    for stage, n_actions in enumerate((3, 4, 4, 5)):
        assert PAPER_PLAN.stage(stage).n_actions == n_actions
        action, q_values = policy.act(image, PAPER_PLAN.stage(stage))
        assert len(q_values) == n_actions and 0 <= action < n_actions
    _, from_paraphrase = policy.act(image, parse_instruction("Locate the bread. Grab it, walk to the refrigerator "
                                                             "and put it inside!"))
    _, from_plan = policy.act(image, PAPER_PLAN)
    assert from_paraphrase == pytest.approx(from_plan)  # one structure, one model text



def test_actions_the_plan_does_not_use_are_never_chosen(tmp_path: Path) -> None:
    policy = Policy.from_checkpoint(save_checkpoint(tmp_path / "model.pt", make_checkpoint(n_actions=8)))
    fill = parse_instruction("find the cup, take it, go to the sink, and fill the cup with water")
    assert fill.action_ids == (0, 1, 2, 3, 6, 7) and fill.n_actions == 8  # no place (4), no open (5)
    with torch.no_grad():
        policy.network.advantage.bias[[4, 5]] += 1e6  # the head's best rows by far
    for seed in range(5):
        action, q_values = policy.act(camera_image(seed), fill)
        assert len(q_values) == 8 and action in fill.action_ids
        assert action == max(fill.action_ids, key=lambda a: q_values[a])


def test_bad_images_are_clear_errors(policy_path: Path) -> None:
    policy = Policy.from_checkpoint(policy_path)
    bad_images = [camera_image(size=128), camera_image().astype(np.float32), camera_image()[:, :, 0], [[0, 0, 0]]]
    for image in bad_images:
        with pytest.raises(ValueError, match=r"image must be a \(64, 64, 3\) uint8 array"):
            policy.act(image, PAPER_PLAN.stage(0))


def test_bad_plans_are_clear_errors(tmp_path: Path) -> None:
    policy = Policy.from_checkpoint(save_checkpoint(tmp_path / "stage1.pt", make_checkpoint(n_actions=3, stage=0)))
    with pytest.raises(TypeError, match="the policy acts on a Plan .* got str"):
        policy.act(camera_image(), "find the bread")
    with pytest.raises(TypeError, match="got str"):
        policy.act_features(np.zeros(policy.encoder.feature_dim, np.float32), "find the bread")
    with pytest.raises(ValueError, match="needs 5 actions but this model was trained with 3"):
        policy.act(camera_image(), PAPER_PLAN)


def test_a_broken_file_is_a_checkpoint_error(tmp_path: Path) -> None:
    path = tmp_path / "model.pt"
    path.write_bytes(b"nope")
    with pytest.raises(CheckpointError):
        Policy.from_checkpoint(path)


SHIPPED = Path(__file__).resolve().parents[1] / "src" / "icl_policy_node" / "models" / "icl_paper_kitchen.pt"


@pytest.mark.slow  # greedy episodes with the shipped model
def test_the_shipped_model_follows_the_paper_instruction() -> None:
    from icl_policy_node.training.evaluate import evaluate

    policy = Policy.from_checkpoint(SHIPPED)
    assert (policy.n_actions, policy.config.task.image_size, policy.checkpoint.stage) == (5, 128, 3)
    assert policy.checkpoint.training_state == {}  # shipped without the optimizer and target network
    action, q_values = policy.act(camera_image(size=128), PAPER_PLAN.stage(2))
    assert len(q_values) == 4 and 0 <= action < 4
    report = evaluate(SHIPPED, episodes=5, seed=0, objects=("bread",))
    assert report.success_rate >= 0.6  # the shipped model: 1.00 over 100 held-out bread episodes (seed 0)


def test_the_shipped_plan_renders_the_stage_texts_it_was_trained_on() -> None:
    policy = Policy.from_checkpoint(SHIPPED)
    stored = policy.checkpoint.plan["stages"]
    assert policy.plan == PAPER_PLAN
    for name in ("bowl", "bread", "vase"):
        stages = policy.plan.retarget(name).stages
        assert stages == tuple(text.replace("bread", name) for text in stored)
        tokens = [policy.vocabulary.encode(text, policy.config.model.max_tokens) for text in stages]
        assert all(policy.vocabulary.UNK_ID not in ids for ids in tokens)

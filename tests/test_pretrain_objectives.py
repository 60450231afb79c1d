"""The sim encoder's pretraining objectives (labels, label-free contrastive) and the probe that compares them."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest
import torch

from icl_bringup.core import cli
from icl_instruction_node.core.catalogue import PICKABLE
from icl_policy_node.core.encoders import SimCNN, build_encoder, load_encoder
from icl_policy_node.core.train_config import PRETRAIN_OBJECTIVES, ConfigError, TrainConfig
from icl_policy_node.training import pretrain
from icl_policy_node.training.pretrain import (MIN_PROBE_FRAMES, collect_frames, collect_images, pretrain_sim_encoder,
                                               probe_encoder, probe_features, probe_frames, save_encoder,
                                               visible_flags)
from icl_policy_node.training.training_run import prepare_encoder
from icl_sim_node.core.world import KitchenWorld

#: The label objective's result for ("tiny", image_size=32, frames=40, epochs=2, seed=0), measured
#: before the label-free objective was added: validation loss, visibility accuracy, sum of all weights.
LABELS_BEFORE = (1.6259973049163818, 0.5652173757553101, 31.86601743672884)


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Pretrain on one thread, as ``icl pretrain-encoder`` does (much faster on a shared 2-core machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _no_labels(*args: object, **kwargs: object) -> None:
    raise AssertionError("the label-free objective read a label")


@pytest.fixture(scope="module")
def contrastive_result() -> pretrain.PretrainResult:
    with pytest.MonkeyPatch.context() as patch:
        for name in ("segmentation", "visible", "visible_objects", "ground_truth"):
            patch.setattr(KitchenWorld, name, _no_labels)
        patch.setattr(pretrain, "frame_labels", _no_labels)
        return pretrain_sim_encoder("tiny", image_size=32, frames=48, epochs=2, seed=0, batch_size=16,
                                    objective="contrastive")


def test_the_contrastive_objective_learns_from_the_frames_alone(contrastive_result: pretrain.PretrainResult) -> None:
    result = contrastive_result
    assert result.objective == "contrastive" and result.frames == 48
    assert result.validation_visible_accuracy is None
    assert len(result.epoch_losses) == 2 and result.epoch_losses[1] < result.epoch_losses[0]
    assert 0.0 < result.validation_loss < np.log(2 * 4 - 1)  # 4 held-out frames: a guess scores log(7)
    assert result.state_dict.keys() == SimCNN().state_dict().keys()  # the projection head is dropped


def test_the_contrastive_encoder_is_standardised_like_the_label_one(contrastive_result: pretrain.PretrainResult,
                                                                    tmp_path: Path) -> None:
    path = save_encoder(tmp_path / "encoder_sim.pt", contrastive_result, "tiny")
    assert json.loads(torch.load(path, weights_only=True)["note"])["objective"] == "contrastive"
    encoder = load_encoder("sim", path)
    features = encoder.encode(collect_images("tiny", 32, 48, seed=0))
    assert features.shape == (48, SimCNN.feature_dim)
    assert np.abs(features.mean(axis=0)).max() < 1e-3
    spread = encoder.network.feature_std.numpy() > 1e-3
    assert spread.sum() > SimCNN.feature_dim // 2
    assert np.allclose(features.std(axis=0, ddof=1)[spread], 1.0, atol=1e-3)


def test_the_label_objective_is_unchanged() -> None:
    result = pretrain_sim_encoder("tiny", image_size=32, frames=40, epochs=2, seed=0)
    weights = float(sum(value.double().sum() for value in result.state_dict.values()))
    assert result.objective == "labels"
    assert (result.validation_loss, result.validation_visible_accuracy, weights) == pytest.approx(LABELS_BEFORE,
                                                                                                  rel=1e-4)


def test_each_pretraining_frame_is_drawn_once_for_its_image_and_its_labels(monkeypatch: pytest.MonkeyPatch) -> None:
    """The image and the segmentation mask of a frame come from one camera draw (the visibility
    measurement draws at its own resolution); ``test_the_label_objective_is_unchanged`` pins the result."""
    from icl_sim_node.core import scene

    sizes: list[int] = []
    capture = scene._capture

    def counted(client: int, size: int, *args: object) -> object:
        sizes.append(size)
        return capture(client, size, *args)

    monkeypatch.setattr(scene, "_capture", counted)
    images, _ = collect_frames("tiny", 32, 30, seed=0)
    assert len(images) == 30
    assert 30 <= sizes.count(32) < 1.5 * 30  # one draw a frame, and a few of the held objects' sprites


def test_a_training_run_pretrains_with_its_objective() -> None:
    config = TrainConfig().replace(**{"task.layout": "tiny", "task.image_size": 32, "encoder.pretrain_frames": 24, "encoder.pretrain_epochs": 1, "encoder.pretrain_objective": "contrastive"})
    encoder, result = prepare_encoder(config)
    assert result is not None and result.objective == "contrastive" and encoder.feature_dim == SimCNN.feature_dim
    assert TrainConfig().encoder.pretrain_objective == "labels"


@pytest.mark.parametrize("make", [lambda: TrainConfig().replace(**{"encoder.pretrain_objective": "bogus"}),
                                  lambda: TrainConfig().replace(**{"encoder.pretrain_objective": "bogus"}),
                                  lambda: pretrain_sim_encoder("tiny", 32, 8, 1, objective="bogus")])
def test_an_unknown_objective_is_a_config_error_naming_the_choices(make) -> None:
    with pytest.raises(ConfigError, match=f"pretrain_objective 'bogus'; supported: {', '.join(PRETRAIN_OBJECTIVES)}"):
        make()


@pytest.mark.parametrize(("argv", "message"), [
    (["--objective", "bogus"], "argument --objective: invalid choice: 'bogus'"),
    (["--probe-frames", "-1"], "--probe-frames must be 0 (no probe) or >= 6, got -1"),
    (["--probe-frames", "3"], "--probe-frames must be 0 (no probe) or >= 6, got 3"),
])
def test_the_cli_refuses_a_bad_objective_or_probe(argv: list[str], message: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["pretrain-encoder", *argv, "--out", str(tmp_path / "e.pt")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "e.pt").exists()


@pytest.mark.parametrize("objective", PRETRAIN_OBJECTIVES)
def test_too_few_frames_is_a_clear_error_not_a_crash(objective: str, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["pretrain-encoder", "--layout", "tiny", "--frames", "1", "--objective", objective,
                     "--out", str(tmp_path / "e.pt")]) == 2
    assert "pretraining needs at least 2 frames (one held out), got 1" in capsys.readouterr().err
    assert not (tmp_path / "e.pt").exists()


def test_the_cli_pretrains_label_free_and_probes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "e.pt"
    assert cli.main(["pretrain-encoder", "--layout", "tiny", "--image-size", "32", "--frames", "24", "--epochs", "1",
                     "--objective", "contrastive", "--probe-frames", "30", "--out", str(out)]) == 0
    report = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert report["objective"] == "contrastive" and report["validation_visible_accuracy"] is None
    assert report["probe"]["frames"] == 30 and 0.0 <= report["probe"]["visible_accuracy"] <= 1.0
    assert load_encoder("sim", out).feature_dim == SimCNN.feature_dim


@pytest.fixture(scope="module")
def tiny_probe_frames() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return probe_frames("tiny", 32, 60)


def test_the_probe_scores_features_that_hold_the_labels_perfectly_and_constant_ones_at_the_floor(
        tiny_probe_frames: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    images, labels, held = tiny_probe_frames
    assert len(images) == len(labels) == len(held) == 60 and set(held) - {0}
    told = np.hstack([visible_flags(labels), np.eye(len(PICKABLE) + 1)[held], labels[:, -1:]]) * 10.0
    oracle = probe_features(told, images, labels, held)
    assert oracle.visible_accuracy > 0.99 and oracle.held_accuracy == 1.0 and oracle.free_ahead_r2 > 0.95
    constant = probe_features(np.ones((60, 8)), images, labels, held)
    assert constant.visible_accuracy == constant.visible_majority_accuracy
    assert (constant.coverage_r2, constant.free_ahead_r2) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert constant.held_accuracy < 1.0 and constant.nearest_neighbour_share == 0.0


def test_the_nearest_neighbour_share_skips_repeated_images(
        tiny_probe_frames: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    images, labels, held = (array[:4].copy() for array in tiny_probe_frames)
    images[3] = images[0]
    features = np.array([[3.0, 4.0], [3.0, 4.5], [0.0, 10.0], [3.0, 4.0]])
    expected = np.mean([0.5 / 5.0, 0.5 / np.hypot(3.0, 4.5), np.hypot(3.0, 5.5) / 10.0])
    assert probe_features(features, images, labels, held).nearest_neighbour_share == pytest.approx(expected)


def test_a_probe_of_too_few_frames_is_an_error() -> None:
    with pytest.raises(ValueError, match=f"a probe needs at least {MIN_PROBE_FRAMES} distinct frames"):
        probe_frames("tiny", 32, 3)


def test_the_probe_of_an_encoder_reports_every_number(contrastive_result: pretrain.PretrainResult,
                                                      tiny_probe_frames: tuple[np.ndarray, np.ndarray, np.ndarray]
                                                      ) -> None:
    result = probe_encoder(build_encoder("sim", contrastive_result.state_dict), "tiny", 32, 60)
    images, labels, held = tiny_probe_frames
    encoded = build_encoder("sim", contrastive_result.state_dict).encode(images)
    assert result == probe_features(encoded, images, labels, held)
    assert 0.0 <= result.visible_accuracy <= 1.0 and result.nearest_neighbour_share > 0.0

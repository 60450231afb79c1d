"""Frozen visual encoders: torchvision-compatible ResNet18, the sim CNN and its pretraining on
segmentation-labelled frames of the tiny kitchen, the feature cache."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from icl_instruction_node.core.catalogue import ALL_OBJECTS
from icl_sim_node.core.objects import SEG_IDS
from icl_sim_node.core.world import KitchenWorld, WorldConfig
from icl_policy_node.core.encoders import EncoderError, ResNet18, SimCNN, build_encoder, load_encoder
from icl_policy_node.core.features import FeatureCache
from icl_policy_node.training.pretrain import GRID, collect_frames, frame_labels, pretrain_sim_encoder, save_encoder

#: A sample of torchvision resnet18 state-dict keys and shapes.
TORCHVISION_KEYS = {
    "conv1.weight": (64, 3, 7, 7),
    "bn1.running_mean": (64,),
    "layer1.0.conv1.weight": (64, 64, 3, 3),
    "layer2.0.downsample.0.weight": (128, 64, 1, 1),
    "layer2.0.downsample.1.running_var": (128,),
    "layer3.1.bn2.weight": (256,),
    "layer4.1.conv2.weight": (512, 512, 3, 3),
    "layer4.1.bn2.num_batches_tracked": (),
    "fc.weight": (1000, 512),
    "fc.bias": (1000,),
}


def images(count: int, size: int = 64, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (count, size, size, 3), dtype=np.uint8)


def test_resnet18_has_torchvision_key_names() -> None:
    state = ResNet18().state_dict()
    assert len(state) == 122  # torchvision's resnet18 has 122 entries (62 parameters, 60 buffers)
    for key, shape in TORCHVISION_KEYS.items():
        assert tuple(state[key].shape) == shape, key
    assert not any("mean" == key or "std" == key for key in state)


def test_resnet18_loads_a_state_dict_file(tmp_path: Path) -> None:
    torch.manual_seed(0)
    source = ResNet18()
    for module in source.modules():  # non-trivial batch-norm statistics
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.1, 0.1)
            module.running_var.uniform_(0.5, 1.5)
    path = tmp_path / "resnet18-imagenet.pth"
    torch.save(source.state_dict(), path)
    encoder = load_encoder("resnet18", path)
    batch = images(2)
    features = encoder.encode(batch)
    assert features.shape == (2, 512) and features.dtype == np.float32
    with torch.no_grad():
        expected = source.eval()(torch.from_numpy(batch).permute(0, 3, 1, 2).float() / 255)
    np.testing.assert_allclose(features, expected.numpy(), rtol=1e-4, atol=1e-5)
    assert not any(p.requires_grad for p in encoder.network.parameters())
    assert not encoder.network.training


def test_resnet18_without_weights_is_a_clear_error() -> None:
    with pytest.raises(EncoderError, match="encoder 'resnet18' needs weights.*ImageNet"):
        load_encoder("resnet18", None)
    with pytest.raises(EncoderError, match="does not exist"):
        load_encoder("resnet18", "/nonexistent/resnet18.pth")


def test_bad_weight_files_are_clear_errors(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(EncoderError, match="cannot read encoder weights"):
        load_encoder("resnet18", garbage)
    wrong = tmp_path / "sim.pt"
    torch.save(SimCNN().state_dict(), wrong)
    with pytest.raises(EncoderError, match="weights do not fit encoder 'resnet18'"):
        load_encoder("resnet18", wrong)
    with pytest.raises(EncoderError, match="unknown encoder 'vgg'; supported: sim, resnet18"):
        build_encoder("vgg", {})


def test_sim_encoder_resizes_and_rejects_bad_images() -> None:
    encoder = build_encoder("sim", SimCNN().state_dict())
    assert encoder.encode(images(3, size=128)).shape == (3, 128)
    assert encoder.encode(images(1, size=64)).shape == (1, 128)
    with pytest.raises(EncoderError, match=r"shape \(N, H, W, 3\) and dtype uint8, got shape \(4, 4, 3\) dtype uint8"):
        encoder.encode(images(1)[0, :4, :4])
    with pytest.raises(EncoderError, match="dtype float32"):
        encoder.encode(images(1).astype(np.float32))


@pytest.mark.slow
def test_feature_cache_encodes_each_state_once() -> None:
    encoder = build_encoder("sim", SimCNN().state_dict())
    cache = FeatureCache(encoder)
    frames = {key: images(1, seed=key)[0] for key in range(300)}  # more than the first table allocation
    calls: list[int] = []

    def render(key: int) -> np.ndarray:
        calls.append(key)
        return frames[key]

    first = {key: cache.features(key, lambda key=key: render(key)).copy() for key in frames}
    again = {key: cache.features(key, lambda key=key: render(key)) for key in frames}
    assert calls == list(frames) and len(cache) == 300 and cache.hits == 300
    for key in frames:
        np.testing.assert_array_equal(first[key], again[key])
    np.testing.assert_allclose(first[7], encoder.encode(frames[7][None])[0])


def test_labels_come_from_the_segmentation_and_visibility() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=64)) as world:
        world.reset(start_pose=(3, 3, 1))
        labels = frame_labels(world)
        coverage = labels[: len(SEG_IDS) * GRID * GRID].reshape(len(SEG_IDS), GRID * GRID)
        flags = labels[len(SEG_IDS) * GRID * GRID: -1]
        seg = world.segmentation()
        for name, seg_id in SEG_IDS.items():
            assert coverage[seg_id - 1].mean() == np.float32((seg == seg_id).mean())
        assert (coverage.sum(axis=0) <= 1.0 + 1e-6).all()
        assert [ALL_OBJECTS[i] for i in np.flatnonzero(flags)] == sorted(world.visible_objects(), key=ALL_OBJECTS.index)
        assert 0.0 <= labels[-1] <= 1.0


@pytest.mark.slow
def test_frames_are_distinct_states_and_pretraining_fits_them(tmp_path: Path) -> None:
    images, labels = collect_frames("tiny", 64, 40, seed=0)
    assert images.shape == (40, 64, 64, 3) and images.dtype == np.uint8
    assert len({image.tobytes() for image in images}) > 30
    result = pretrain_sim_encoder("tiny", image_size=64, frames=160, epochs=4, seed=0)
    assert result.frames == 160
    assert result.validation_visible_accuracy > 0.8
    path = save_encoder(tmp_path / "encoder_sim.pt", result, "tiny")
    encoder = load_encoder("sim", path)
    assert encoder.encode(images[:2]).shape == (2, 128)

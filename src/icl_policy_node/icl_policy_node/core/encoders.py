"""Frozen visual encoders: image (N x H x W x 3 uint8) -> E_image (N x feature_dim float32).

* ``resnet18``: the paper's preset. A ResNet18 written here with torchvision's state-dict key
  names (``conv1``, ``bn1``, ``layer1.0.conv1``, ``layer2.0.downsample.0``, ``fc``, ...), so a
  torchvision ImageNet file loads as is; torchvision itself is not needed. Features are the
  512-d global-average-pooled output.
* ``sim`` (default): a small CNN pretrained on frames of the simulated kitchen
  (:mod:`icl_policy_node.training.pretrain`) and then frozen.

Both take raw uint8 images and do their own scaling/normalisation.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from icl_policy_node.core.train_config import ENCODERS

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class EncoderError(ValueError):
    """An encoder that cannot be built or an image it cannot take; the message says why."""


def images_to_tensor(images: np.ndarray) -> torch.Tensor:
    """Check a batch of RGB uint8 images (N x H x W x 3) and turn it into float N x 3 x H x W in [0, 1]."""
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3:
        shape = getattr(images, "shape", None)
        dtype = getattr(images, "dtype", type(images).__name__)
        raise EncoderError(f"expected images of shape (N, H, W, 3) and dtype uint8, got shape {shape} dtype {dtype}")
    return torch.from_numpy(np.array(images, dtype=np.uint8)).permute(0, 3, 1, 2).float().div_(255.0)


class BasicBlock(nn.Module):
    """ResNet basic block (torchvision names: conv1, bn1, conv2, bn2, downsample)."""

    def __init__(self, in_channels: int, channels: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(nn.Conv2d(in_channels, channels, 1, stride, bias=False),
                                            nn.BatchNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Residual block forward pass."""
        identity = x if self.downsample is None else self.downsample(x)
        out = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(out)) + identity)


class ResNet18(nn.Module):
    """ResNet18 with torchvision's module names; ``forward`` returns the 512-d pooled features."""

    feature_dim = 512

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths = (64, 128, 256, 512)
        in_channels = 64
        for index, width in enumerate(widths, start=1):
            stride = 1 if index == 1 else 2
            setattr(self, f"layer{index}", nn.Sequential(BasicBlock(in_channels, width, stride),
                                                         BasicBlock(width, width, 1)))
            in_channels = width
        self.fc = nn.Linear(512, 1000)  # kept only so ImageNet state dicts load with strict keys
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Images in [0, 1] (N x 3 x H x W) -> N x 512 features."""
        x = (x - self.mean) / self.std
        x = self.maxpool(F.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(F.adaptive_avg_pool2d(x, 1), 1)


class SimCNN(nn.Module):
    """Small CNN for the simulated kitchen: images are resized to 64 x 64, features are 128-d.

    The features are standardised with the per-dimension mean and standard deviation measured on
    the pretraining frames (buffers ``feature_mean`` and ``feature_std``, saved with the weights),
    so that every dimension that tells states apart has a comparable scale for the DQN.
    """

    input_size = 64
    feature_dim = 128

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(3, 32, 5, 2, 2), nn.ReLU(),
            nn.Conv2d(32, 64, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(),
        )
        self.project = nn.Linear(64 * 4 * 4, self.feature_dim)
        self.register_buffer("feature_mean", torch.zeros(self.feature_dim))
        self.register_buffer("feature_std", torch.ones(self.feature_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Images in [0, 1] (N x 3 x H x W) -> N x 128 standardised features."""
        if x.shape[-2:] != (self.input_size, self.input_size):
            x = F.interpolate(x, size=(self.input_size, self.input_size), mode="area")
        return (self.project(torch.flatten(self.conv(x), 1)) - self.feature_mean) / self.feature_std

    @torch.no_grad()
    def standardise(self, images: torch.Tensor) -> None:
        """Set ``feature_mean`` / ``feature_std`` from a batch of images in [0, 1]."""
        self.feature_mean.zero_()
        self.feature_std.fill_(1.0)
        raw = torch.cat([self(chunk) for chunk in images.split(256)])
        self.feature_mean.copy_(raw.mean(dim=0))
        self.feature_std.copy_(raw.std(dim=0).clamp(min=1e-3))


class FrozenEncoder:
    """A frozen encoder in eval mode: ``encode(images uint8) -> features float32 numpy``."""

    def __init__(self, name: str, network: nn.Module) -> None:
        self.name = name
        self.network = network.eval()
        for parameter in self.network.parameters():
            parameter.requires_grad_(False)
        self.feature_dim: int = int(network.feature_dim)

    @property
    def device(self) -> torch.device:
        """Where the network runs (see :meth:`to`)."""
        return next(self.network.parameters()).device

    def to(self, device: torch.device | str) -> "FrozenEncoder":
        """Move the network to ``device``; :meth:`encode` still takes and returns host arrays."""
        self.network.to(device)
        return self

    @torch.no_grad()
    def encode(self, images: np.ndarray, batch_size: int = 64) -> np.ndarray:
        """Encode N x H x W x 3 uint8 images into an N x feature_dim float32 array."""
        tensor = images_to_tensor(images)
        chunks = [self.network(tensor[i:i + batch_size].to(self.device)) for i in range(0, len(tensor), batch_size)]
        return torch.cat(chunks).cpu().numpy().astype(np.float32, copy=False)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The network's weights (saved in checkpoints so a policy can run the same encoder)."""
        return self.network.state_dict()


#: Image features each encoder makes, by name.
ENCODER_FEATURES: dict[str, int] = {"resnet18": ResNet18.feature_dim, "sim": SimCNN.feature_dim}


def make_network(name: str) -> nn.Module:
    """An untrained encoder network by name."""
    if name == "resnet18":
        return ResNet18()
    if name == "sim":
        return SimCNN()
    raise EncoderError(f"unknown encoder {name!r}; supported: {', '.join(ENCODERS)}")


def load_state_file(path: str | Path) -> dict[str, torch.Tensor]:
    """Read a state-dict file safely (``weights_only=True``); a bad file is an :class:`EncoderError`."""
    path = Path(path)
    if not path.is_file():
        raise EncoderError(f"encoder weights file {str(path)!r} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for a corrupt or hostile file
        raise EncoderError(f"cannot read encoder weights {str(path)!r}: {error}") from None
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise EncoderError(f"encoder weights {str(path)!r} hold a {type(state).__name__}, not a state dict")
    return state


def build_encoder(name: str, state: dict[str, torch.Tensor] | None) -> FrozenEncoder:
    """Build the frozen encoder ``name`` with weights ``state`` (a state dict with its key names)."""
    network = make_network(name)
    if state is None:
        hint = ("an ImageNet ResNet18 state dict (torchvision's resnet18-f37072fd.pth)" if name == "resnet18"
                else "the file written by 'icl pretrain-encoder'")
        raise EncoderError(f"encoder {name!r} needs weights: give encoder_weights = path to {hint}")
    try:
        network.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise EncoderError(f"weights do not fit encoder {name!r}: {error}") from None
    return FrozenEncoder(name, network)


def load_encoder(name: str, weights_path: str | Path | None) -> FrozenEncoder:
    """Build the frozen encoder ``name`` from a weights file; no file is a clear :class:`EncoderError`."""
    return build_encoder(name, load_state_file(weights_path) if weights_path else None)

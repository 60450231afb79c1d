"""``icl pretrain-encoder``: pretrain the ``sim`` CNN on frames of the kitchen, then freeze it.

Frames come from random discrete states of a layout (random pose; hand empty or holding a random
pickable object; sometimes an object already placed; sometimes doors shut, things switched on,
containers filled or objects dirty). Two objectives (``pretrain_objective``):

* ``labels`` (default): each frame is labelled from the world's segmentation ground truth: for
  every catalogue object, the share of each cell of a 4 x 4 image grid it covers ("where"), and
  whether it is visible by the world's rule ("which"); for every object state the world draws
  (:data:`STATE_LABELS`), whether it shows (the object in view or in hand, with that state); plus
  how many cells are free straight ahead (0..4), the one label not read from the mask, which tells
  walls apart from open floor.
* ``contrastive``: label-free (SimCLR): the same frames, never labelled; the CNN learns to map two
  random views of a frame (a shift of a few pixels, a brightness change) close together and the
  other frames' views far apart.

The CNN's 128-d bottleneck, standardised on the pretraining frames, is then what the DQN sees.
:func:`probe_encoder` measures what any encoder's features tell about frames (linear probes of the
labels, nearest-neighbour separation) without training a DQN, the same way for both objectives.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from icl_common.core.atomic_files import write_atomically
from icl_instruction_node.core.catalogue import (ALL_OBJECTS, OPENABLE, PICKABLE, POUR_TARGETS, RECEPTACLES,
                                                  SUBSTANCES, TOGGLEABLE, WASHABLE)
from icl_sim_node.core.objects import SEG_IDS, state_tags
from icl_sim_node.core.world import KitchenWorld, Pose, WorldConfig, WorldState, looks

from icl_policy_node.core.encoders import FrozenEncoder, SimCNN, build_encoder, images_to_tensor
from icl_policy_node.core.train_config import PRETRAIN_OBJECTIVES, ConfigError

LOG = logging.getLogger("icl.pretrain")
GRID = 4
MAX_AHEAD = 4
#: Every (object, look tag) the world can draw (:func:`~icl_sim_node.core.objects.state_tags`); one label each.
STATE_LABELS: tuple[tuple[str, str], ...] = tuple((name, tag) for name in ALL_OBJECTS for tag in state_tags(name))
#: Chance that a random pretraining state changes each object state from the layout's look.
STATE_CHANCE = 0.3
#: How many labels are flags (visible per object, then the state labels).
N_FLAGS = len(ALL_OBJECTS) + len(STATE_LABELS)
#: The contrastive objective's views of a 64 x 64 input: shifted by up to this many pixels each way...
VIEW_SHIFT = 3
#: ... and scaled in brightness by a factor in 1 +- VIEW_BRIGHTNESS / 2.
VIEW_BRIGHTNESS = 0.2
#: Temperature of the contrastive loss, and the size of the projection it compares views in.
CONTRASTIVE_TEMPERATURE = 0.2
PROJECTION_DIM = 64
#: The fewest frames pretraining takes: one to fit, one held out.
MIN_PRETRAIN_FRAMES = 2


@dataclass(frozen=True)
class PretrainResult:
    """Weights of the pretrained CNN, how they were made and how well they fit frames they did not train on."""

    state_dict: dict[str, torch.Tensor]
    objective: str
    validation_loss: float
    #: Held-out accuracy of the label head's visibility flags; None for a label-free objective.
    validation_visible_accuracy: float | None
    epoch_losses: tuple[float, ...]
    frames: int
    seconds: float

    def summary(self) -> str:
        """One line for the log: objective, time and the held-out fit."""
        accuracy = ("" if self.validation_visible_accuracy is None
                    else f", held-out visibility accuracy {self.validation_visible_accuracy:.3f}")
        return (f"{self.objective} objective, {self.frames} frames, {self.seconds:.1f} s, held-out loss "
                f"{self.validation_loss:.4f}{accuracy}")


def random_state(world: KitchenWorld, rng: np.random.Generator) -> WorldState:
    """A random reachable-looking state: any pose, maybe holding an object, maybe one placed."""
    poses = world.free_poses()
    pose: Pose = poses[int(rng.integers(len(poses)))]
    pickable = [name for name in PICKABLE if name in world.objects]
    receptacles = [name for name in RECEPTACLES if name in world.objects]
    held = str(rng.choice(pickable)) if rng.random() < 0.6 else None
    placed: tuple[tuple[str, str], ...] = ()
    others = [name for name in pickable if name != held]
    if rng.random() < 0.2 and others:
        placed = ((str(rng.choice(others)), str(rng.choice(receptacles))),)

    def some(names: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(sorted(name for name in names if name in world.objects and rng.random() < STATE_CHANCE))

    contents = tuple((name, str(rng.choice(SUBSTANCES))) for name in some(POUR_TARGETS))
    return WorldState(pose, held, placed, closed=some(OPENABLE), switched_on=some(TOGGLEABLE),
                      contents=contents, dirty=some(WASHABLE))


def frame_labels(world: KitchenWorld) -> np.ndarray:
    """Targets of the current frame: coverage grid and visibility per object, free cells ahead."""
    seg = world.segmentation()
    height, width = seg.shape
    rows = (np.arange(height) * GRID // height)[:, None]
    columns = (np.arange(width) * GRID // width)[None, :]
    block = (rows * GRID + columns).ravel()
    counts = np.zeros((len(SEG_IDS) + 1, GRID * GRID))
    np.add.at(counts, (seg.ravel().astype(np.int64), block), 1.0)
    coverage = counts[1:] / (height * width / GRID**2)
    visible = world.visible_objects()
    flags = np.array([name in visible for name in ALL_OBJECTS], dtype=float)
    tags, held = looks(world.state), world.state.held
    shown = np.array([tag in tags.get(name, ()) and (name in visible or name == held) for name, tag in STATE_LABELS],
                     dtype=float)
    return np.concatenate([coverage.ravel(), flags, shown, [_free_ahead(world) / MAX_AHEAD]]).astype(np.float32)


def _free_ahead(world: KitchenWorld) -> int:
    state = world.state
    for steps in range(MAX_AHEAD):
        state, outcome = world.transition(state, 0)
        if outcome.event != "moved":
            return steps
    return MAX_AHEAD


def _random_worlds(layout: str, image_size: int, frames: int, seed: int) -> Iterator[KitchenWorld]:
    """The world set to each of ``frames`` distinct random states of ``layout`` in turn."""
    rng = np.random.default_rng(seed)
    seen: set[WorldState] = set()
    # One cached frame: the image and the segmentation of a state come from one draw.
    with KitchenWorld(WorldConfig(layout=layout, image_size=image_size, seed=seed, render_cache_size=1)) as world:
        attempts = 0
        while len(seen) < frames and attempts < 20 * frames:
            attempts += 1
            state = random_state(world, rng)
            if state in seen:
                continue
            seen.add(state)
            world.set_state(state)
            yield world


def collect_frames(layout: str, image_size: int, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``frames`` distinct random states of ``layout``: images (N x H x W x 3 uint8) and labels."""
    images, labels = [], []
    for world in _random_worlds(layout, image_size, frames, seed):
        images.append(np.array(world.render()))
        labels.append(frame_labels(world))
    return np.stack(images), np.stack(labels)


def collect_images(layout: str, image_size: int, frames: int, seed: int) -> np.ndarray:
    """The images of :func:`collect_frames` (same states, same order) without reading any label."""
    return np.stack([np.array(world.render()) for world in _random_worlds(layout, image_size, frames, seed)])


def visible_flags(labels: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """The "visible" label of every catalogue object (N x len(ALL_OBJECTS)), from :func:`frame_labels` rows."""
    n_coverage = len(SEG_IDS) * GRID * GRID
    return labels[:, n_coverage:n_coverage + len(ALL_OBJECTS)]


def _label_loss(outputs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    n_coverage = len(SEG_IDS) * GRID * GRID
    coverage = F.binary_cross_entropy_with_logits(outputs[:, :n_coverage], labels[:, :n_coverage])
    flags = F.binary_cross_entropy_with_logits(outputs[:, n_coverage:n_coverage + N_FLAGS],
                                               labels[:, n_coverage:n_coverage + N_FLAGS])
    ahead = F.mse_loss(torch.sigmoid(outputs[:, -1]), labels[:, -1])
    return coverage + flags + ahead


def _held_out(n_frames: int) -> int:
    """How many of the first frames are kept out of the fit to measure it (a tenth, at least one)."""
    return max(1, n_frames // 10)


def _fit(parameters: list[nn.Parameter], batch_loss: Callable[[torch.Tensor], torch.Tensor], n_frames: int,
         epochs: int, seed: int, batch_size: int) -> tuple[float, ...]:
    """Minimise ``batch_loss(frame indices)`` with Adam over all but the held-out frames; the mean
    loss of each epoch."""
    optimizer = torch.optim.Adam(parameters, lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    n_val = _held_out(n_frames)
    epoch_losses = []
    for epoch in range(epochs):
        order = torch.randperm(n_frames - n_val, generator=generator) + n_val
        total = 0.0
        for index in order.split(batch_size):
            loss = batch_loss(index)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(index)
        epoch_losses.append(total / (n_frames - n_val))
        LOG.info("pretrain epoch %d/%d: loss %.4f", epoch + 1, epochs, epoch_losses[-1])
    return tuple(epoch_losses)


def _downsampled(images: np.ndarray) -> torch.Tensor:
    """Images as the SimCNN's input (N x 3 x 64 x 64 in [0, 1])."""
    return F.interpolate(images_to_tensor(images), size=(SimCNN.input_size,) * 2, mode="area")


def _fit_to_labels(images: np.ndarray, labels: np.ndarray, epochs: int, seed: int,
                   batch_size: int) -> tuple[SimCNN, float, float, tuple[float, ...]]:
    """The ``labels`` objective: the SimCNN plus a linear head fit to the frames' labels; returns the
    encoder, the held-out loss and visibility accuracy, and the epoch losses."""
    inputs, targets = _downsampled(images), torch.from_numpy(labels)
    encoder = SimCNN()
    head = nn.Linear(SimCNN.feature_dim, labels.shape[1])
    epoch_losses = _fit([*encoder.parameters(), *head.parameters()],
                        lambda index: _label_loss(head(encoder(inputs[index])), targets[index]),
                        len(inputs), epochs, seed, batch_size)
    n_val = _held_out(len(inputs))
    with torch.no_grad():
        outputs = head(encoder(inputs[:n_val]))
        encoder.standardise(inputs)
        validation_loss = float(_label_loss(outputs, targets[:n_val]))
        accuracy = float(((visible_flags(outputs) > 0) == (visible_flags(targets[:n_val]) > 0.5)).float().mean())
    return encoder, validation_loss, accuracy, epoch_losses


def random_views(inputs: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """A random view of each image (N x 3 x H x W in [0, 1]): shifted by up to :data:`VIEW_SHIFT`
    pixels each way (edges repeated) and made brighter or darker by up to :data:`VIEW_BRIGHTNESS` / 2."""
    n, _, height, width = inputs.shape
    padded = F.pad(inputs, (VIEW_SHIFT,) * 4, mode="replicate")
    offsets = torch.randint(0, 2 * VIEW_SHIFT + 1, (n, 2), generator=generator).tolist()
    shifted = torch.stack([padded[i, :, y:y + height, x:x + width] for i, (y, x) in enumerate(offsets)])
    brightness = 1.0 + VIEW_BRIGHTNESS * (torch.rand(n, 1, 1, 1, generator=generator) - 0.5)
    return (shifted * brightness).clamp(0.0, 1.0)


def contrastive_loss(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """SimCLR's NT-Xent: each of the 2N projected views must pick out its twin (same frame) among the
    other 2N - 1, by cosine similarity over :data:`CONTRASTIVE_TEMPERATURE`."""
    views = F.normalize(torch.cat([first, second]), dim=1)
    similarity = (views @ views.T / CONTRASTIVE_TEMPERATURE).fill_diagonal_(float("-inf"))
    n = len(first)
    twins = torch.cat([torch.arange(n, 2 * n), torch.arange(n)])
    return F.cross_entropy(similarity, twins)


def _fit_contrastive(images: np.ndarray, epochs: int, seed: int,
                     batch_size: int) -> tuple[SimCNN, float, tuple[float, ...]]:
    """The ``contrastive`` objective, from the images alone: the SimCNN plus a small projection head
    (dropped after pretraining) fit so that two :func:`random_views` of a frame map close together and
    views of the other frames of the batch far apart; returns the encoder, the held-out loss and the
    epoch losses."""
    inputs = _downsampled(images)
    encoder = SimCNN()
    head = nn.Sequential(nn.Linear(SimCNN.feature_dim, SimCNN.feature_dim), nn.ReLU(),
                         nn.Linear(SimCNN.feature_dim, PROJECTION_DIM))
    views = torch.Generator().manual_seed(seed + 1)

    def batch_loss(index: torch.Tensor) -> torch.Tensor:
        both = head(encoder(torch.cat([random_views(inputs[index], views), random_views(inputs[index], views)])))
        return contrastive_loss(*both.chunk(2))

    epoch_losses = _fit([*encoder.parameters(), *head.parameters()], batch_loss, len(inputs), epochs, seed,
                        batch_size)
    n_val = _held_out(len(inputs))
    with torch.no_grad():
        views.manual_seed(seed)
        validation_loss = float(batch_loss(torch.arange(n_val)))
        encoder.standardise(inputs)
    return encoder, validation_loss, epoch_losses


def check_objective(objective: str) -> None:
    """Refuse an unknown pretraining objective with a :class:`ConfigError` naming the supported ones."""
    if objective not in PRETRAIN_OBJECTIVES:
        raise ConfigError(f"unsupported pretrain_objective {objective!r}; supported: {', '.join(PRETRAIN_OBJECTIVES)}")


def frames_per_layout(layouts: Sequence[str], frames: int) -> list[tuple[str, int]]:
    """``frames`` split as evenly as possible over ``layouts``: (layout, count), the first layouts
    taking the remainder; a layout whose share is 0 (fewer frames than layouts) is left out."""
    share, extra = divmod(frames, len(layouts))
    counts = [(name, share + (index < extra)) for index, name in enumerate(layouts)]
    return [(name, count) for name, count in counts if count]


def pretrain_sim_encoder(layout: str | Sequence[str], image_size: int = 128, frames: int = 1500, epochs: int = 12,
                         seed: int = 0, batch_size: int = 64, objective: str = "labels") -> PretrainResult:
    """Collect frames of ``layout`` (or of several layouts, :func:`frames_per_layout` of them each) and
    fit the SimCNN to them by ``objective`` (:data:`PRETRAIN_OBJECTIVES`): ``labels`` fits the world's
    labels of each frame; ``contrastive`` renders the same frames but never reads a label."""
    check_objective(objective)
    if frames < MIN_PRETRAIN_FRAMES:
        raise ValueError(f"pretraining needs at least {MIN_PRETRAIN_FRAMES} frames (one held out), got {frames}")
    start = time.perf_counter()
    torch.manual_seed(seed)
    accuracy: float | None = None
    shares = frames_per_layout((layout,) if isinstance(layout, str) else tuple(layout), frames)
    if objective == "labels":
        parts = [collect_frames(name, image_size, count, seed) for name, count in shares]
        images, labels = (np.concatenate(column) for column in zip(*parts))
        encoder, validation_loss, accuracy, epoch_losses = _fit_to_labels(images, labels, epochs, seed, batch_size)
    else:
        images = np.concatenate([collect_images(name, image_size, count, seed) for name, count in shares])
        encoder, validation_loss, epoch_losses = _fit_contrastive(images, epochs, seed, batch_size)
    return PretrainResult(encoder.state_dict(), objective, validation_loss, accuracy, epoch_losses, len(images),
                          time.perf_counter() - start)


def save_encoder(path: str | Path, result: PretrainResult, layout: str) -> Path:
    """Write the pretrained weights (a state dict plus a JSON note of how they were made)."""
    path = Path(path)
    note = {"layout": layout, "objective": result.objective, "frames": result.frames,
            "seconds": round(result.seconds, 1), "validation_visible_accuracy": result.validation_visible_accuracy,
            "validation_loss": result.validation_loss}
    payload = {"state_dict": result.state_dict, "note": json.dumps(note)}
    write_atomically(path, lambda stream: torch.save(payload, stream))
    return path


@dataclass(frozen=True)
class ProbeResult:
    """What a frozen encoder's features tell about frames, measured without training a DQN (:func:`probe_encoder`).

    Linear probes (ridge regression) are fit on the first two thirds of the probe frames and
    scored on the rest; the nearest-neighbour share is over the frames with distinct images.
    """

    #: Accuracy of every object's visibility flag, and what predicting each flag's commoner value scores.
    visible_accuracy: float
    visible_majority_accuracy: float
    #: Mean over objects (both values held out) of (hit rate + correct-rejection rate) / 2.
    visible_balanced_accuracy: float
    #: Accuracy of naming the held object (or none).
    held_accuracy: float
    #: R^2 of the objects' coverage of the 4 x 4 grid cells, and of the free cells straight ahead.
    coverage_r2: float
    free_ahead_r2: float
    #: Mean distance from a frame's features to the nearest other frame's, over its norm.
    nearest_neighbour_share: float
    frames: int

    def to_dict(self) -> dict[str, float]:
        """The numbers, rounded to 4 places."""
        return {name: round(value, 4) for name, value in dataclasses.asdict(self).items()}


#: Seed of the probe's frames: the same frames whatever the encoder's pretraining seed.
PROBE_SEED = 1000
#: The probes' ridge penalty (the features are standardised, so one value suits every encoder).
PROBE_RIDGE = 1.0
#: The fewest frames a probe takes (a third of them are scored).
MIN_PROBE_FRAMES = 6


def _ridge_predictions(features: np.ndarray, targets: np.ndarray, n_fit: int) -> np.ndarray:
    """Fit ``targets`` (N x K) on the first ``n_fit`` rows of ``features`` by ridge regression with an
    intercept; the predictions for the other rows."""
    design = np.hstack([features, np.ones((len(features), 1))])
    penalty = PROBE_RIDGE * np.eye(design.shape[1])
    penalty[-1, -1] = 0.0  # the intercept is not penalised
    weights = np.linalg.solve(design[:n_fit].T @ design[:n_fit] + penalty, design[:n_fit].T @ targets[:n_fit])
    return design[n_fit:] @ weights


def _r2(predicted: np.ndarray, truth: np.ndarray, fit_mean: np.ndarray) -> float:
    """Coefficient of determination against predicting the fit frames' mean."""
    return float(1.0 - ((predicted - truth) ** 2).sum() / max(((truth - fit_mean) ** 2).sum(), 1e-12))


def _balanced_accuracy(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Mean over the columns where both values occur of (hit rate + correct-rejection rate) / 2."""
    both = truth.any(axis=0) & (~truth).any(axis=0)
    if not both.any():
        return float("nan")
    hits = (predicted & truth).sum(axis=0)[both] / truth.sum(axis=0)[both]
    rejections = (~predicted & ~truth).sum(axis=0)[both] / (~truth).sum(axis=0)[both]
    return float(((hits + rejections) / 2).mean())


def _nearest_neighbour_share(features: np.ndarray) -> float:
    """Mean over rows of the distance to the nearest other row, over the row's norm."""
    tensor = torch.from_numpy(features)
    distances = torch.cdist(tensor, tensor).fill_diagonal_(float("inf")).min(dim=1).values
    return float((distances / tensor.norm(dim=1).clamp(min=1e-12)).mean())


def probe_frames(layout: str, image_size: int, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The probe's frames: ``frames`` random states of ``layout`` (seed :data:`PROBE_SEED`, the same for
    every encoder): images, :func:`frame_labels` and the held object (0 none, else 1 + its :data:`PICKABLE` index)."""
    images, labels, held = [], [], []
    for world in _random_worlds(layout, image_size, frames, PROBE_SEED):
        images.append(np.array(world.render()))
        labels.append(frame_labels(world))
        held.append(PICKABLE.index(world.state.held) + 1 if world.state.held else 0)
    if len(images) < MIN_PROBE_FRAMES:
        raise ValueError(f"a probe needs at least {MIN_PROBE_FRAMES} distinct frames, layout {layout!r} gave "
                         f"{len(images)}")
    return np.stack(images), np.stack(labels), np.array(held)


def probe_features(features: np.ndarray, images: np.ndarray, labels: np.ndarray, held: np.ndarray) -> ProbeResult:
    """Score an encoder's ``features`` of the :func:`probe_frames` (see :class:`ProbeResult`)."""
    features, targets, n_fit = features.astype(np.float64), labels.astype(np.float64), len(features) * 2 // 3
    visible = visible_flags(targets) > 0.5
    predicted_visible = _ridge_predictions(features, visible.astype(np.float64), n_fit) > 0.5
    held_one_hot = np.eye(len(PICKABLE) + 1)[held]
    coverage = targets[:, :len(SEG_IDS) * GRID * GRID]
    _, distinct = np.unique(images.reshape(len(images), -1), axis=0, return_index=True)
    return ProbeResult(
        visible_accuracy=float((predicted_visible == visible[n_fit:]).mean()),
        visible_majority_accuracy=float(((visible[:n_fit].mean(axis=0) > 0.5) == visible[n_fit:]).mean()),
        visible_balanced_accuracy=_balanced_accuracy(predicted_visible, visible[n_fit:]),
        held_accuracy=float((_ridge_predictions(features, held_one_hot, n_fit).argmax(axis=1) == held[n_fit:]).mean()),
        coverage_r2=_r2(_ridge_predictions(features, coverage, n_fit), coverage[n_fit:], coverage[:n_fit].mean(axis=0)),
        free_ahead_r2=_r2(_ridge_predictions(features, targets[:, -1:], n_fit), targets[n_fit:, -1:],
                          targets[:n_fit, -1:].mean(axis=0)),
        nearest_neighbour_share=_nearest_neighbour_share(features[np.sort(distinct)]),
        frames=len(features))


def probe_encoder(encoder: FrozenEncoder, layout: str, image_size: int, frames: int = 1500) -> ProbeResult:
    """Probe ``encoder`` on the :func:`probe_frames` of ``layout`` without training a DQN."""
    images, labels, held = probe_frames(layout, image_size, frames)
    return probe_features(encoder.encode(images), images, labels, held)


def main(argv: Sequence[str] | None = None) -> int:
    """``icl pretrain-encoder --layout kitchen --out encoder_sim.pt [--objective contrastive] [--probe-frames 1500]``."""
    parser = argparse.ArgumentParser(prog="icl pretrain-encoder", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--layout", default="kitchen", help="world layout to render frames from")
    parser.add_argument("--image-size", type=int, default=128, help="camera image side in pixels")
    parser.add_argument("--frames", type=int, default=1500, help="how many distinct states to render")
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objective", default="labels", choices=PRETRAIN_OBJECTIVES,
                        help="labels: fit the world's labels of each frame; contrastive: tell each frame's "
                             "random views from the other frames' (label-free)")
    parser.add_argument("--probe-frames", type=int, default=0,
                        help="> 0: then probe the encoder on this many labelled frames of the layout (see "
                             "probe_encoder)")
    parser.add_argument("--out", default="encoder_sim.pt", help="where to write the weights")
    args = parser.parse_args(argv)
    if args.probe_frames != 0 and args.probe_frames < MIN_PROBE_FRAMES:
        parser.error(f"--probe-frames must be 0 (no probe) or >= {MIN_PROBE_FRAMES}, got {args.probe_frames}")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)
    try:
        result = pretrain_sim_encoder(args.layout, args.image_size, args.frames, args.epochs, args.seed,
                                      objective=args.objective)
        probe = (probe_encoder(build_encoder("sim", result.state_dict), args.layout, args.image_size,
                               args.probe_frames) if args.probe_frames else None)
    except ValueError as error:
        print(f"icl pretrain-encoder: {error}", file=sys.stderr)
        return 2
    save_encoder(args.out, result, args.layout)
    accuracy = result.validation_visible_accuracy
    report = {"out": str(args.out), "objective": result.objective, "frames": result.frames,
              "seconds": round(result.seconds, 1), "validation_loss": round(result.validation_loss, 4),
              "validation_visible_accuracy": None if accuracy is None else round(accuracy, 4)}
    if probe is not None:
        report["probe"] = probe.to_dict()
    print(json.dumps(report))
    return 0

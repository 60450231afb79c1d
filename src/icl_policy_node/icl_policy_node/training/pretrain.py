"""``icl pretrain-encoder``: pretrain the ``sim`` CNN on frames of the kitchen, then freeze it.

Frames come from random discrete states of a layout (random pose; hand empty or holding a random
pickable object; sometimes an object already placed; sometimes doors shut, things switched on,
containers filled or objects dirty). Each frame is labelled from the world's segmentation ground
truth: for every catalogue object, the share of each cell of a 4 x 4 image grid it covers
("where"), and whether it is visible by the world's rule ("which"); for every object state the
world draws (:data:`STATE_LABELS`), whether it shows (the object in view or in hand, with that
state); plus how many cells are free straight ahead (0..4), the one label not read from the mask,
which tells walls apart from open floor. The CNN's 128-d bottleneck is then what the DQN sees.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from icl_instruction_node.core.catalogue import (ALL_OBJECTS, OPENABLE, PICKABLE, POUR_TARGETS, RECEPTACLES,
                                                  SUBSTANCES, TOGGLEABLE, WASHABLE)
from icl_sim_node.core.objects import SEG_IDS, state_tags
from icl_sim_node.core.world import KitchenWorld, Pose, WorldConfig, WorldState, looks

from icl_policy_node.core.encoders import SimCNN, images_to_tensor

LOG = logging.getLogger("icl.pretrain")
GRID = 4
MAX_AHEAD = 4
#: Every (object, look tag) the world can draw (:func:`~icl_sim_node.core.objects.state_tags`); one label each.
STATE_LABELS: tuple[tuple[str, str], ...] = tuple((name, tag) for name in ALL_OBJECTS for tag in state_tags(name))
#: Chance that a random pretraining state changes each object state from the layout's look.
STATE_CHANCE = 0.3
#: How many labels are flags (visible per object, then the state labels).
N_FLAGS = len(ALL_OBJECTS) + len(STATE_LABELS)


@dataclass(frozen=True)
class PretrainResult:
    """Weights of the pretrained CNN and how well it fits frames it did not train on."""

    state_dict: dict[str, torch.Tensor]
    validation_visible_accuracy: float
    validation_loss: float
    frames: int
    seconds: float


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


def collect_frames(layout: str, image_size: int, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``frames`` distinct random states of ``layout``: images (N x H x W x 3 uint8) and labels."""
    rng = np.random.default_rng(seed)
    images, labels, seen = [], [], set()
    with KitchenWorld(WorldConfig(layout=layout, image_size=image_size, seed=seed, render_cache_size=0)) as world:
        attempts = 0
        while len(images) < frames and attempts < 20 * frames:
            attempts += 1
            state = random_state(world, rng)
            if state in seen:
                continue
            seen.add(state)
            world.set_state(state)
            images.append(np.array(world.render()))
            labels.append(frame_labels(world))
    return np.stack(images), np.stack(labels)


def _loss(outputs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    n_coverage = len(SEG_IDS) * GRID * GRID
    coverage = F.binary_cross_entropy_with_logits(outputs[:, :n_coverage], labels[:, :n_coverage])
    flags = F.binary_cross_entropy_with_logits(outputs[:, n_coverage:n_coverage + N_FLAGS],
                                               labels[:, n_coverage:n_coverage + N_FLAGS])
    ahead = F.mse_loss(torch.sigmoid(outputs[:, -1]), labels[:, -1])
    return coverage + flags + ahead


def pretrain_sim_encoder(layout: str, image_size: int = 128, frames: int = 1500, epochs: int = 12,
                         seed: int = 0, batch_size: int = 64) -> PretrainResult:
    """Collect labelled frames of ``layout`` and fit the SimCNN (plus a linear label head) to them."""
    start = time.perf_counter()
    torch.manual_seed(seed)
    images, labels = collect_frames(layout, image_size, frames, seed)
    inputs = F.interpolate(images_to_tensor(images), size=(SimCNN.input_size,) * 2, mode="area")
    targets = torch.from_numpy(labels)
    n_val = max(1, len(inputs) // 10)
    encoder = SimCNN()
    head = nn.Linear(SimCNN.feature_dim, labels.shape[1])
    optimizer = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    for epoch in range(epochs):
        order = torch.randperm(len(inputs) - n_val, generator=generator) + n_val
        for index in order.split(batch_size):
            loss = _loss(head(encoder(inputs[index])), targets[index])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        LOG.info("pretrain epoch %d/%d: loss %.4f", epoch + 1, epochs, loss.item())
    with torch.no_grad():
        outputs = head(encoder(inputs[:n_val]))
        encoder.standardise(inputs)
        validation_loss = float(_loss(outputs, targets[:n_val]))
        n_coverage = len(SEG_IDS) * GRID * GRID
        predicted = outputs[:, n_coverage:n_coverage + len(ALL_OBJECTS)] > 0
        truth = targets[:n_val, n_coverage:n_coverage + len(ALL_OBJECTS)] > 0.5
        accuracy = float((predicted == truth).float().mean())
    return PretrainResult(encoder.state_dict(), accuracy, validation_loss, len(inputs), time.perf_counter() - start)


def save_encoder(path: str | Path, result: PretrainResult, layout: str) -> Path:
    """Write the pretrained weights (a state dict plus a JSON note of how they were made)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    note = {"layout": layout, "frames": result.frames, "seconds": round(result.seconds, 1),
            "validation_visible_accuracy": result.validation_visible_accuracy, "validation_loss": result.validation_loss}
    temporary = path.with_name(f".{path.name}.tmp")
    torch.save({"state_dict": result.state_dict, "note": json.dumps(note)}, temporary)
    temporary.replace(path)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``icl pretrain-encoder --layout kitchen --out encoder_sim.pt``."""
    parser = argparse.ArgumentParser(prog="icl pretrain-encoder", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--layout", default="kitchen", help="world layout to render frames from")
    parser.add_argument("--image-size", type=int, default=128, help="camera image side in pixels")
    parser.add_argument("--frames", type=int, default=1500, help="how many distinct states to render")
    parser.add_argument("--epochs", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="encoder_sim.pt", help="where to write the weights")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)
    try:
        result = pretrain_sim_encoder(args.layout, args.image_size, args.frames, args.epochs, args.seed)
    except ValueError as error:
        print(f"icl pretrain-encoder: {error}", file=sys.stderr)
        return 2
    save_encoder(args.out, result, args.layout)
    print(json.dumps({"out": str(args.out), "frames": result.frames, "seconds": round(result.seconds, 1),
                      "validation_visible_accuracy": round(result.validation_visible_accuracy, 4),
                      "validation_loss": round(result.validation_loss, 4)}))
    return 0

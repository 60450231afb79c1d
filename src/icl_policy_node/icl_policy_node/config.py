"""The trainer's one frozen configuration (its defaults are the ROS trainer node's parameters).

Two presets: ``default`` (tuned so that the four-stage paper example trains on a 2-core CPU in
well under half an hour) and ``paper`` (the paper's values: frozen ImageNet ResNet18 at 224 px,
RMSProp at 1e-4, epsilon decaying over the whole stage, 12 000 episodes per stage).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

#: The paper's example instruction (Table II).
PAPER_INSTRUCTION = "find the bread, take it, go to the fridge, and place the bread inside"

ENCODERS: tuple[str, ...] = ("sim", "resnet18")
OPTIMIZERS: tuple[str, ...] = ("rmsprop", "adam")
SCALINGS: tuple[str, ...] = ("incremental", "norm", "div10")
SHAPINGS: tuple[str, ...] = ("neutral", "positive")


class ConfigError(ValueError):
    """A configuration value outside what the trainer supports; the message names it."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (saved in the run folder and every checkpoint)."""

    # task
    instruction: str = PAPER_INSTRUCTION
    objects: tuple[str, ...] = ("bowl", "bread", "vase")  # empty: only the instruction's object
    curriculum: bool = True  # False: train the final stage from scratch with the same budget
    layout: str = "kitchen"
    image_size: int = 128
    holdout_fraction: float = 0.2  # of the free start poses, kept for evaluation
    seed: int = 1
    # visual encoder (frozen)
    encoder: str = "sim"
    encoder_weights: str = ""  # resnet18: ImageNet state dict; sim: pretrained file ("" = pretrain now)
    pretrain_frames: int = 1500
    pretrain_epochs: int = 12
    # model
    max_tokens: int = 16
    lstm_hidden: int = 64
    hidden_sizes: tuple[int, ...] = (640, 512, 256)
    # DQN
    optimizer: str = "adam"
    learning_rate: float = 5e-4
    gamma: float = 0.97
    n_step: int = 3  # n-step returns (1 = the paper's plain one-step DQN target)
    batch_size: int = 128
    replay_capacity: int = 100_000
    learning_starts: int = 1_000
    updates_per_step: float = 0.25  # gradient updates per environment step
    target_sync_updates: int = 250
    grad_clip: float = 10.0
    # exploration and episodes
    epsilon_start: float = 0.9
    epsilon_restart: float = 0.5  # epsilon at the start of every later stage (it starts from trained weights)
    epsilon_end: float = 0.0  # after the decay training episodes are greedy, so a stage exits on greedy success
    epsilon_decay_fraction: float = 0.2  # of the stage's episode budget
    maxtime: int = 200
    n_envs: int = 8
    # curriculum: a stage ends after its budget, or when the success of the greedy policy over
    # `success_window` episodes reaches `success_threshold` (checked every `greedy_check_every`
    # episodes once `min_stage_episodes` and the epsilon decay are done)
    stage_episodes: int = 3_000
    min_stage_episodes: int = 300
    success_threshold: float = 0.95
    success_window: int = 100
    greedy_check_every: int = 100  # episodes between greedy checks of the exit rule (after the minimum)
    # reward (DESIGN.md)
    step_penalty: float = -0.05
    stage_rewards: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0)
    reward_scaling: str = "incremental"
    reward_shaping: str = "positive"
    # outputs
    exp_name: str = "icl"
    runs_dir: str = "runs"
    checkpoint_every: int = 500  # episodes
    torch_threads: int = 1

    def __post_init__(self) -> None:
        _check_choice("encoder", self.encoder, ENCODERS)
        _check_choice("optimizer", self.optimizer, OPTIMIZERS)
        _check_choice("reward_scaling", self.reward_scaling, SCALINGS)
        _check_choice("reward_shaping", self.reward_shaping, SHAPINGS)
        positive = ("image_size", "max_tokens", "lstm_hidden", "batch_size", "replay_capacity", "maxtime",
                    "n_envs", "stage_episodes", "success_window", "target_sync_updates", "checkpoint_every",
                    "torch_threads", "pretrain_frames", "pretrain_epochs", "n_step", "greedy_check_every")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("epsilon_start", "epsilon_restart", "epsilon_end", "epsilon_decay_fraction",
                     "success_threshold", "gamma", "holdout_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.learning_rate <= 0 or self.updates_per_step <= 0:
            raise ConfigError("learning_rate and updates_per_step must be > 0, got "
                              f"{self.learning_rate!r} and {self.updates_per_step!r}")
        if self.min_stage_episodes < 0:
            raise ConfigError(f"min_stage_episodes must be >= 0, got {self.min_stage_episodes!r}")
        if self.encoder == "resnet18" and self.image_size < 32:
            raise ConfigError(f"resnet18 needs image_size >= 32, got {self.image_size}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict of every field."""
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """The config as indented JSON (what the run folder's config.json holds)."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        """Build a config from :meth:`to_dict` output; unknown keys are an error naming them."""
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(f"unknown config keys {unknown}; known: {', '.join(known)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**values)

    def replace(self, **changes: Any) -> "TrainConfig":
        """A copy with some fields changed (validated like a new config)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ConfigError(f"unknown config keys {unknown}")
        return dataclasses.replace(self, **changes)


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"unsupported {name} {value!r}; supported: {', '.join(allowed)}")


#: Named presets; ``icl train --preset NAME`` starts from one and applies the flags on top.
PRESETS: dict[str, TrainConfig] = {
    "default": TrainConfig(),
    "paper": TrainConfig(
        encoder="resnet18", image_size=224, optimizer="rmsprop", learning_rate=1e-4, gamma=0.99,
        n_step=1, batch_size=64, updates_per_step=1.0, target_sync_updates=1_000, epsilon_decay_fraction=1.0,
        stage_episodes=12_000, min_stage_episodes=12_000, epsilon_restart=0.9, reward_shaping="neutral",
    ),
}


def preset(name: str) -> TrainConfig:
    """The preset called ``name``; an unknown name is an error listing the known ones."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]

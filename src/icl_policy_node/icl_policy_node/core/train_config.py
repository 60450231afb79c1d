"""The trainer's one frozen configuration (its defaults are the ROS trainer node's parameters).

Two presets: ``default`` (tuned so that the four-stage paper example trains on one core of a
2-core CPU in under 8 minutes, docs/learning.md "Speed and stability") and ``paper`` (the paper's
values: frozen ImageNet ResNet18 at 224 px, RMSProp at 1e-4, epsilon decaying over the whole
stage, 12 000 episodes per stage).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from icl_instruction_node.core.parser import PAPER_INSTRUCTION
from icl_sim_node.core.rewards import SHAPED_REWARD, RewardConfig

from icl_policy_node.core.devices import DEVICES

ENCODERS: tuple[str, ...] = ("sim", "resnet18")
OPTIMIZERS: tuple[str, ...] = ("rmsprop", "adam")
POLICY_NETWORKS: tuple[str, ...] = ("online", "target")


#: Flat reward keys of configs written before the reward was nested -> their RewardConfig field.
LEGACY_REWARD_KEYS = {"step_penalty": "step_penalty", "stage_rewards": "stage_rewards",
                      "reward_scaling": "scaling", "reward_shaping": "shaping"}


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
    learning_rate_drop: float = 0.25  # factor on learning_rate once a stage's greedy check reached ...
    learning_rate_drop_at: float = 0.85  # ... this success (for the rest of the stage)
    gamma: float = 0.97
    n_step: int = 3  # n-step returns (1 = the paper's plain one-step DQN target)
    batch_size: int = 512
    replay_capacity: int = 100_000
    learning_starts: int = 1_000
    updates_per_step: float = 0.0625  # gradient updates per environment step (x batch_size: 32 samples per step)
    target_sync_updates: int = 250  # hard target sync period (when target_tau is 0)
    target_tau: float = 0.02  # > 0: Polyak-average the target after every update instead
    grad_clip: float = 10.0
    bf16_updates: bool = True  # the update's forward passes under bfloat16 autocast (AMX / tensor cores)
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
    greedy_check_replay: bool = True  # the checks' transitions go to the replay buffer
    policy_network: str = "online"  # the weights that act, are checked and kept: online, or target (Polyak)
    # reward (DESIGN.md): the paper's values with positive shaping; `--set reward.shaping=neutral`
    reward: RewardConfig = SHAPED_REWARD
    # outputs
    exp_name: str = "icl"
    runs_dir: str = "runs"
    checkpoint_every: int = 500  # episodes
    torch_threads: int = 1
    device: str = "auto"  # auto (a GPU when torch sees one), cpu, cuda or cuda:N; not part of a run's identity

    def __post_init__(self) -> None:
        _check_choice("encoder", self.encoder, ENCODERS)
        _check_choice("optimizer", self.optimizer, OPTIMIZERS)
        if not isinstance(self.reward, RewardConfig):
            raise ConfigError(f"reward must be a RewardConfig, got {self.reward!r}")
        positive = ("image_size", "max_tokens", "lstm_hidden", "batch_size", "replay_capacity", "maxtime",
                    "n_envs", "stage_episodes", "success_window", "target_sync_updates", "checkpoint_every",
                    "torch_threads", "pretrain_frames", "pretrain_epochs", "n_step", "greedy_check_every")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        _check_choice("device", self.device.partition(":")[0], DEVICES)
        _check_choice("policy_network", self.policy_network, POLICY_NETWORKS)
        for name in ("epsilon_start", "epsilon_restart", "epsilon_end", "epsilon_decay_fraction",
                     "success_threshold", "gamma", "holdout_fraction", "target_tau", "learning_rate_drop",
                     "learning_rate_drop_at"):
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
        """Build a config from :meth:`to_dict` output; unknown keys are an error naming them.

        Run folders and checkpoints written before the reward was nested (flat ``step_penalty``,
        ``stage_rewards``, ``reward_scaling``, ``reward_shaping``) load too.
        """
        data = dict(data)
        legacy = {new: data.pop(old) for old, new in LEGACY_REWARD_KEYS.items() if old in data}
        if legacy:
            data["reward"] = {**data.get("reward", {}), **legacy}
        if "reward" in data:
            try:
                data["reward"] = RewardConfig.from_dict(data["reward"])
            except ValueError as error:
                raise ConfigError(str(error)) from None
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown config keys {unknown}; known: {', '.join(sorted(known))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    def replace(self, **changes: Any) -> "TrainConfig":
        """A copy with some fields changed (validated like a new config); ``reward.NAME`` keys change
        one field of the nested reward config, e.g. ``replace(**{"reward.shaping": "neutral"})``."""
        reward = {key.split(".", 1)[1]: changes.pop(key) for key in list(changes) if key.startswith("reward.")}
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ConfigError(f"unknown config keys {unknown}")
        if reward:
            try:
                changes["reward"] = RewardConfig.from_dict({**changes.get("reward", self.reward).to_dict(), **reward})
            except ValueError as error:
                raise ConfigError(str(error)) from None
        return dataclasses.replace(self, **changes)

    @classmethod
    def field_defaults(cls) -> dict[str, Any]:
        """Every settable field with the default preset's value; the reward's as ``reward.NAME``."""
        defaults = cls()
        flat = {f.name: getattr(defaults, f.name) for f in dataclasses.fields(cls) if f.name != "reward"}
        flat.update({f"reward.{f.name}": getattr(defaults.reward, f.name) for f in dataclasses.fields(RewardConfig)})
        return flat


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"unsupported {name} {value!r}; supported: {', '.join(allowed)}")


#: Named presets; ``icl train --preset NAME`` starts from one and applies the flags on top.
PRESETS: dict[str, TrainConfig] = {
    "default": TrainConfig(),
    "paper": TrainConfig(
        encoder="resnet18", image_size=224, optimizer="rmsprop", learning_rate=1e-4, gamma=0.99,
        n_step=1, batch_size=64, updates_per_step=1.0, target_sync_updates=1_000, target_tau=0.0,
        bf16_updates=False, learning_rate_drop=1.0, epsilon_decay_fraction=1.0,
        stage_episodes=12_000, min_stage_episodes=12_000, epsilon_restart=0.9, reward=RewardConfig(),
    ),
}


def preset(name: str) -> TrainConfig:
    """The preset called ``name``; an unknown name is an error listing the known ones."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]

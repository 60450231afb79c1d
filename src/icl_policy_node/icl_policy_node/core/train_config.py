"""The trainer's one frozen configuration (its defaults are the ROS trainer node's parameters).

Two presets: ``default`` (tuned so that the four-stage paper example trains on one core of a
2-core CPU in minutes and reliably, docs/learning.md "Speed and stability") and ``paper`` (the paper's
values: frozen ImageNet ResNet18 at 224 px, RMSProp at 1e-4, epsilon decaying over the whole
stage, 12 000 episodes per stage).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from icl_common.core.parameters import check_bounds, parameter, replaced
from icl_instruction_node.core.parser import PAPER_INSTRUCTION
from icl_sim_node.core.layouts import GEN_HELDOUT_SEEDS, GEN_PREFIX, GEN_TRAIN_SEEDS, parse_layouts
from icl_sim_node.core.rewards import SHAPED_REWARD, RewardConfig

from icl_policy_node.core.devices import DEVICES, MAX_TORCH_THREADS
from icl_policy_node.core.feature_history import MAX_HISTORY_FRAMES

ENCODERS: tuple[str, ...] = ("sim", "resnet18")
#: What the sim encoder's pretraining fits: the world's labels of each frame, or the frame itself (label-free).
PRETRAIN_OBJECTIVES: tuple[str, ...] = ("labels", "contrastive")
OPTIMIZERS: tuple[str, ...] = ("rmsprop", "adam")
#: The weights that act, are checked and kept; ``target_after_drop``: online until a check of the stage
#: reached ``learning_rate_drop_at``, then the target, synced every ``target_sync_updates`` from there.
POLICY_NETWORKS: tuple[str, ...] = ("online", "target", "target_after_drop")


#: Flat reward keys of configs written before the reward was nested -> their RewardConfig field.
LEGACY_REWARD_KEYS = {"step_penalty": "step_penalty", "stage_rewards": "stage_rewards",
                      "reward_scaling": "scaling", "reward_shaping": "shaping"}


class ConfigError(ValueError):
    """A configuration value outside what the trainer supports; the message names it."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (saved in the run folder and every checkpoint).

    Every field is a parameter of the trainer node too, read-only there: a run's config is fixed
    at its start (it is saved in the run folder and every checkpoint).
    """

    # task
    instruction: str = parameter(PAPER_INSTRUCTION, "the instruction to train (its plan's stages are the curriculum)")
    objects: tuple[str, ...] = parameter(("bowl", "bread", "vase"), "the objects the episodes draw from (empty: "
                                                                    "only the instruction's object)")
    instructions: str = parameter("", "'' = train the instruction above; else the instruction set the episodes "
                                      "draw from: templates, paper or a file, one instruction a line (objects is "
                                      "then unused)")
    heldout_pairs: str = parameter("", "object:receptacle pairs kept out of training, comma-separated ('' with "
                                       "instructions=templates: the default held-out pairs)")
    curriculum: bool = parameter(True, "false: train the final stage from scratch with the same budget")
    layout: str = parameter("kitchen", "the kitchen layout of the training worlds")
    layouts: str = parameter("", "the training layouts the episodes draw from, e.g. gen:0-63 ('' = just layout; "
                                 "held-out generated seeds are refused)")
    image_size: int = parameter(128, "side of the square camera frame, pixels", low=1)
    holdout_fraction: float = parameter(0.2, "share of the free start poses kept for evaluation", low=0.0, high=1.0)
    seed: int = parameter(1, "seed of the run (start poses, exploration, network initialisation)")
    # visual encoder (frozen)
    encoder: str = parameter("sim", "the frozen visual encoder", choices=ENCODERS)
    encoder_weights: str = parameter("", "resnet18: an ImageNet state dict; sim: a pretrained file ('' = "
                                         "pretrain now)")
    pretrain_frames: int = parameter(1500, "frames to pretrain the sim encoder on", low=1)
    pretrain_epochs: int = parameter(12, "epochs of the sim encoder's pretraining", low=1)
    pretrain_objective: str = parameter("labels", "what the sim encoder's pretraining fits: labels (the world's "
                                                  "privileged labels) or contrastive (the frames alone)",
                                        choices=PRETRAIN_OBJECTIVES)
    # model
    max_tokens: int = parameter(16, "instruction tokens the model reads (longer ones are cut)", low=1)
    lstm_hidden: int = parameter(64, "hidden size of the instruction LSTM", low=1)
    hidden_sizes: tuple[int, ...] = parameter((640, 512, 256), "sizes of the fully connected layers before the "
                                                               "dueling head")
    history_frames: int = parameter(1, "frames whose frozen features the MDQN reads, newest first (1: the "
                                       "paper's single frame; k: the last k frames, an episode's first frame "
                                       "repeated until there are k)", low=1, high=MAX_HISTORY_FRAMES)
    # DQN
    optimizer: str = parameter("adam", "the optimizer", choices=OPTIMIZERS)
    learning_rate: float = parameter(5e-4, "the optimizer's learning rate", above=0.0)
    learning_rate_drop: float = parameter(0.25, "factor on learning_rate once a stage's greedy check reached "
                                                "learning_rate_drop_at (for the rest of the stage)",
                                          low=0.0, high=1.0)
    learning_rate_drop_at: float = parameter(0.85, "greedy success that drops the learning rate", low=0.0, high=1.0)
    gamma: float = parameter(0.97, "discount factor", low=0.0, high=1.0)
    n_step: int = parameter(3, "n-step returns (1 = the paper's plain one-step DQN target)", low=1)
    batch_size: int = parameter(512, "transitions per gradient update", low=1)
    replay_capacity: int = parameter(100_000, "transitions the replay buffer keeps", low=1)
    learning_starts: int = parameter(1_000, "environment steps before the first update")
    updates_per_step: float = parameter(0.0625, "gradient updates per environment step (x batch_size: 32 samples "
                                                "per step)", above=0.0)
    target_sync_updates: int = parameter(100, "hard target sync period in updates (when target_tau is 0, and "
                                              "with policy_network target_after_drop once the target acts)",
                                         low=1)
    target_tau: float = parameter(0.0, "> 0: Polyak-average the target after every update instead",
                                  low=0.0, high=1.0)
    grad_clip: float = parameter(10.0, "gradient norm clip")
    advantage_alpha: float = parameter(0.9, "advantage learning (Bellemare et al. 2016): the TD target minus "
                                            "alpha x the target network's gap between the best and the taken "
                                            "action, which widens the action gaps (0: plain Double DQN)",
                                       low=0.0, high=1.0)
    rehearsal_fraction: float = parameter(0.0, "share of each minibatch's rows that keep an earlier stage's "
                                               "Q-values by distillation (0: none; against forgetting)",
                                          low=0.0, high=0.9)
    rehearsal_capacity: int = parameter(20_000, "states kept from each finished stage for rehearsal", low=1)
    bf16_updates: bool = parameter(True, "the update's forward passes under bfloat16 autocast where the "
                                         "device has native bfloat16 (AMX / AVX-512 BF16 / CUDA), float32 "
                                         "elsewhere")
    # exploration and episodes
    epsilon_start: float = parameter(0.9, "epsilon at the start of the first stage", low=0.0, high=1.0)
    epsilon_restart: float = parameter(0.5, "epsilon at the start of every later stage (it starts from trained "
                                            "weights)", low=0.0, high=1.0)
    epsilon_end: float = parameter(0.0, "epsilon after the decay (0: training episodes are greedy, so a stage "
                                        "exits on greedy success)", low=0.0, high=1.0)
    epsilon_decay_fraction: float = parameter(0.1, "share of the stage's episode budget over which epsilon decays",
                                              low=0.0, high=1.0)
    guide_fraction: float = parameter(0.5, "share of a later stage's training episodes in which the previous "
                                           "stage's kept weights, reading the previous stage's text, act until "
                                           "its subtasks are done (Jump-Start RL roll-in; 0: off)",
                                      low=0.0, high=1.0)
    failed_start_fraction: float = parameter(0.25, "share of training episodes that start where an episode of the "
                                                  "latest greedy check failed (its plan, layout and start pose), "
                                                  "explored at failed_start_epsilon at least (0: off)",
                                             low=0.0, high=1.0)
    failed_start_epsilon: float = parameter(0.1, "the least epsilon of an episode that starts where a check failed",
                                            low=0.0, high=1.0)
    guide_loop_guard: bool = parameter(False, "the guide acts through a loop guard (a view it saw before in the "
                                              "episode gets its best action not yet tried there), so a guide that "
                                              "loops in a kitchen it does not know still hands over")
    maxtime: int = parameter(200, "steps per episode before it is cut off", low=1)
    n_envs: int = parameter(8, "environments stepped together (inprocess backend)", low=1)
    # curriculum: a stage ends after its budget, or when the success of the greedy policy over
    # `success_window` episodes reaches `success_threshold` (checked every `greedy_check_every`
    # episodes once `min_stage_episodes` and the epsilon decay are done)
    stage_episodes: int = parameter(3_000, "a stage's episode budget", low=1)
    min_stage_episodes: int = parameter(300, "episodes before a stage may exit on greedy success", low=0)
    success_threshold: float = parameter(0.95, "greedy success over success_window episodes that ends a stage",
                                         low=0.0, high=1.0)
    success_window: int = parameter(100, "episodes of a greedy check", low=1)
    greedy_check_every: int = parameter(100, "episodes between greedy checks of the exit rule (after the "
                                             "minimum)", low=1)
    greedy_check_replay: bool = parameter(True, "the checks' transitions go to the replay buffer")
    check_loop_guard: bool = parameter(False, "the greedy checks act through a loop guard, as the policy node's "
                                              "loop_guard and icl evaluate --loop-guard do (the exit and the kept "
                                              "weights are judged as that policy)")
    stage_retries: int = parameter(2, "times a later stage that ends below success_threshold starts again from "
                                      "the previous stage's checkpoint (the best attempt is kept)", low=0)
    check_early_stop: bool = parameter(False, "a greedy check stops once it can neither pass nor beat the "
                                              "stage's best check (its episodes go to training instead)")
    check_cycle_stop: bool = parameter(True, "a greedy-check episode ends as failed once its situation comes "
                                             "back (the world's state, the task's progress and the model's "
                                             "input): a frozen greedy policy then repeats the cycle until "
                                             "maxtime, so the check's successes, and the transitions it "
                                             "feeds the replay buffer, are the same in fewer steps (not with "
                                             "check_loop_guard, whose choices depend on the past)")
    check_confirm_episodes: int = parameter(300, "episodes a greedy check that passes plays on with the same "
                                                 "weights; the stage exits only if all its episodes together "
                                                 "still pass (0: a check of success_window episodes decides)",
                                            low=0)
    policy_network: str = parameter("target_after_drop", "the weights that act, are checked and kept: online, "
                                                         "target (a snapshot of the online weights, synced every "
                                                         "target_sync_updates; Polyak-averaged with target_tau > "
                                                         "0), or target_after_drop (online until a check of the "
                                                         "stage reached learning_rate_drop_at, then the target as "
                                                         "a snapshot: synced to the checked weights there and "
                                                         "every target_sync_updates after)",
                                    choices=POLICY_NETWORKS)
    # reward (DESIGN.md): the paper's values with positive shaping; `--set reward.shaping=neutral`
    reward: RewardConfig = parameter(SHAPED_REWARD, "the reward the sim pays (the paper's values, positive "
                                                    "shaping)")
    # outputs
    exp_name: str = parameter("icl", "experiment name, part of the run folder's name")
    runs_dir: str = parameter("runs", "where run folders are made")
    checkpoint_every: int = parameter(500, "episodes between checkpoints (and one at each stage end)", low=1)
    final_eval_episodes: int = parameter(100, "greedy held-out episodes of every stage's text on the final model, "
                                              "for summary.json (0: none)", low=0)
    torch_threads: int = parameter(0, "intra-op threads of torch (0: OMP_NUM_THREADS where set, else one per "
                                      "CPU; not part of a run's identity)", low=0,
                                   high=MAX_TORCH_THREADS)
    device: str = parameter("auto", "auto (a GPU when torch sees one), cpu, cuda or cuda:N; not part of a run's "
                                    "identity")

    def __post_init__(self) -> None:
        _check_choice("encoder", self.encoder, ENCODERS)
        _check_choice("pretrain_objective", self.pretrain_objective, PRETRAIN_OBJECTIVES)
        _check_choice("optimizer", self.optimizer, OPTIMIZERS)
        if not isinstance(self.reward, RewardConfig):
            raise ConfigError(f"reward must be a RewardConfig, got {self.reward!r}")
        _check_choice("device", self.device.partition(":")[0], DEVICES)
        _check_choice("policy_network", self.policy_network, POLICY_NETWORKS)
        check_bounds(self, ConfigError)
        _check_training_layouts(self.layouts)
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
        try:
            return replaced(self, changes)
        except ConfigError:
            raise
        except ValueError as error:  # the nested reward config's, or an unknown key
            raise ConfigError(str(error)) from None

    @classmethod
    def field_defaults(cls) -> dict[str, Any]:
        """Every settable field with the default preset's value; the reward's as ``reward.NAME``."""
        defaults = cls()
        flat = {f.name: getattr(defaults, f.name) for f in dataclasses.fields(cls) if f.name != "reward"}
        flat.update({f"reward.{f.name}": getattr(defaults.reward, f.name) for f in dataclasses.fields(RewardConfig)})
        return flat


def _check_training_layouts(spec: str) -> None:
    """A :class:`ConfigError` for a bad ``layouts`` list or one that names held-out generated kitchens."""
    if not spec:
        return
    try:
        names = parse_layouts(spec)
    except ValueError as error:
        raise ConfigError(f"layouts: {error}") from None
    heldout = [name for name in names if name.startswith(GEN_PREFIX)
               and int(name.removeprefix(GEN_PREFIX)) in GEN_HELDOUT_SEEDS]
    if heldout:
        shown = ", ".join(heldout[:3]) + (f" and {len(heldout) - 3} more" if len(heldout) > 3 else "")
        verb = "is" if len(heldout) == 1 else "are"
        raise ConfigError(f"layouts: {shown} {verb} held out (generated seeds {GEN_HELDOUT_SEEDS.start}-"
                          f"{GEN_HELDOUT_SEEDS.stop - 1} are for evaluation only); train on seeds "
                          f"{GEN_TRAIN_SEEDS.start}-{GEN_TRAIN_SEEDS.stop - 1}")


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
        guide_fraction=0.0, stage_retries=0, advantage_alpha=0.0, failed_start_fraction=0.0,
        policy_network="online",
    ),
}


def preset(name: str) -> TrainConfig:
    """The preset called ``name``; an unknown name is an error listing the known ones."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]

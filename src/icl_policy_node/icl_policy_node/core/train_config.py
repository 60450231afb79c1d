"""The trainer's one frozen configuration, nested by concern (its defaults are the ROS trainer node's
parameters, named ``group.field``: ``checks.success_threshold``, ``reward.shaping``, ...).

Two presets: ``default`` (tuned so that the four-stage paper example trains on a 2-core CPU in
minutes and reliably; docs/learning.md) and ``paper`` (the paper's values: frozen ImageNet
ResNet18 at 224 px, RMSProp at 1e-4, epsilon decaying over the whole stage, 12 000 episodes per
stage). Each group checks its own bounds and choices when it is built; :class:`TrainConfig`
checks what spans groups.

Run folders and checkpoints written with the flat config (every field at the top) load too:
:meth:`TrainConfig.from_dict` moves each flat key to its group (:data:`FLAT_KEYS`).
"""
from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from typing import Any, Mapping

from icl_common.core.parameters import check_bounds, parameter, replaced
from icl_instruction_node.core.parser import PAPER_INSTRUCTION
from icl_sim_node.core.layouts import GEN_HELDOUT_SEEDS, GEN_PREFIX, GEN_TRAIN_SEEDS, parse_layouts
from icl_sim_node.core.rewards import SHAPED_REWARD, RewardConfig
from icl_sim_node.core.world import IMAGE_SIZE_RANGE

from icl_policy_node.core.devices import DEVICES, MAX_TORCH_THREADS
from icl_policy_node.core.feature_history import MAX_HISTORY_FRAMES

ENCODERS: tuple[str, ...] = ("sim", "resnet18")
#: What the sim encoder's pretraining fits: the world's labels of each frame, or the frame itself (label-free).
PRETRAIN_OBJECTIVES: tuple[str, ...] = ("labels", "contrastive")
OPTIMIZERS: tuple[str, ...] = ("rmsprop", "adam")
#: The weights that act, are checked and kept: the online network throughout, or the online one until
#: a check of the stage reached ``checks.target_acts_at`` and the target (a snapshot) from there.
POLICY_NETWORKS: tuple[str, ...] = ("online", "target_after_check")
#: Widest fully connected layer, and most of them (a config must fit the machine before anything
#: is allocated: 8 layers of 8192 are 0.5 G parameters at most).
MAX_LAYER_WIDTH, MAX_LAYERS = 8192, 8
#: Largest replay buffer: 2 M transitions of the sim encoder's features are about 4 GB.
MAX_REPLAY = 2_000_000
#: A run name is a file name: letters, digits, ``_``, ``-`` and ``.``, not starting with a dot.
RUN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")


class ConfigError(ValueError):
    """A configuration value outside what the trainer supports; the message names it."""


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"unsupported {name} {value!r:.80}; supported: {', '.join(allowed)}")


def _checked(config: Any) -> None:
    """The bounds of every numeric field of a group (:func:`check_bounds`), as a ConfigError."""
    try:
        check_bounds(config, ConfigError)
    except TypeError:  # a wrong type compared with a bound
        bad = next(f.name for f in dataclasses.fields(config)
                   if not isinstance(getattr(config, f.name), (type(f.default), int)))
        raise ConfigError(f"{bad} has the wrong type: {getattr(config, bad)!r:.80}") from None


def _check_training_layouts(spec: str) -> None:
    """A :class:`ConfigError` for a bad ``layouts`` list or one that names held-out generated kitchens."""
    if not spec:
        return
    try:
        names = parse_layouts(spec)
    except ValueError as error:
        raise ConfigError(f"task.layouts: {error}") from None
    heldout = [name for name in names if name.startswith(GEN_PREFIX)
               and int(name.removeprefix(GEN_PREFIX)) in GEN_HELDOUT_SEEDS]
    if heldout:
        shown = ", ".join(heldout[:3]) + (f" and {len(heldout) - 3} more" if len(heldout) > 3 else "")
        verb = "is" if len(heldout) == 1 else "are"
        raise ConfigError(f"task.layouts: {shown} {verb} held out (generated seeds {GEN_HELDOUT_SEEDS.start}-"
                          f"{GEN_HELDOUT_SEEDS.stop - 1} are for evaluation only); train on seeds "
                          f"{GEN_TRAIN_SEEDS.start}-{GEN_TRAIN_SEEDS.stop - 1}")


@dataclass(frozen=True)
class TaskConfig:
    """What the agent is trained to do, and where."""

    instruction: str = parameter(PAPER_INSTRUCTION, "the instruction to train (its plan's stages are the curriculum)")
    objects: tuple[str, ...] = parameter(("bowl", "bread", "vase"), "the objects the episodes draw from (empty: "
                                                                    "only the instruction's object)")
    instructions: str = parameter("", "'' = train the instruction above; else the instruction set the episodes "
                                      "draw from: templates, paper or a file, one instruction a line (objects is "
                                      "then unused)")
    heldout_pairs: str = parameter("", "object:receptacle pairs kept out of training, comma-separated ('' with "
                                       "instructions=templates: the default held-out pairs)")
    layout: str = parameter("kitchen", "the kitchen layout of the training worlds")
    layouts: str = parameter("", "the training layouts the episodes draw from, e.g. gen:0-63 ('' = just layout; "
                                 "held-out generated seeds are refused)")
    image_size: int = parameter(128, "side of the square camera frame, pixels", low=IMAGE_SIZE_RANGE[0],
                                 high=IMAGE_SIZE_RANGE[1])
    holdout_fraction: float = parameter(0.2, "share of the free start poses kept for evaluation", low=0.0, high=1.0)
    maxtime: int = parameter(200, "steps per episode before it is cut off", low=1, high=10_000)

    def __post_init__(self) -> None:
        _checked(self)
        _check_training_layouts(self.layouts)


@dataclass(frozen=True)
class EncoderConfig:
    """The frozen visual encoder."""

    name: str = parameter("sim", "the frozen visual encoder", choices=ENCODERS)
    weights: str = parameter("", "resnet18: an ImageNet state dict; sim: a pretrained file ('' = pretrain now)")
    pretrain_frames: int = parameter(1500, "frames to pretrain the sim encoder on", low=1, high=100_000)
    pretrain_epochs: int = parameter(12, "epochs of the sim encoder's pretraining", low=1, high=1000)
    pretrain_objective: str = parameter("labels", "what the sim encoder's pretraining fits: labels (the world's "
                                                  "privileged labels) or contrastive (the frames alone)",
                                        choices=PRETRAIN_OBJECTIVES)

    def __post_init__(self) -> None:
        _check_choice("encoder.name", self.name, ENCODERS)
        _check_choice("encoder.pretrain_objective", self.pretrain_objective, PRETRAIN_OBJECTIVES)
        _checked(self)


@dataclass(frozen=True)
class ModelConfig:
    """The MDQN's shape."""

    max_tokens: int = parameter(16, "instruction tokens the model reads (longer ones are cut)", low=1, high=256)
    lstm_hidden: int = parameter(64, "hidden size of the instruction LSTM", low=1, high=4096)
    hidden_sizes: tuple[int, ...] = parameter((640, 512, 256), f"sizes of the fully connected layers before the "
                                                               f"dueling head (1 to {MAX_LAYERS} layers, each 1 "
                                                               f"to {MAX_LAYER_WIDTH} wide)")
    history_frames: int = parameter(1, "frames whose frozen features the MDQN reads, newest first (1: the "
                                       "paper's single frame; k: the last k frames, an episode's first frame "
                                       "repeated until there are k)", low=1, high=MAX_HISTORY_FRAMES)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        sizes = self.hidden_sizes
        if not 1 <= len(sizes) <= MAX_LAYERS or not all(
                isinstance(size, int) and not isinstance(size, bool) and 1 <= size <= MAX_LAYER_WIDTH
                for size in sizes):
            raise ConfigError(f"model.hidden_sizes must be 1 to {MAX_LAYERS} layer widths, each an int in "
                              f"1..{MAX_LAYER_WIDTH}, got {sizes!r:.80}")
        _checked(self)


@dataclass(frozen=True)
class DQNConfig:
    """The value learning: targets, replay and the target network."""

    gamma: float = parameter(0.97, "discount factor", low=0.0, high=1.0)
    n_step: int = parameter(3, "n-step returns (1 = the paper's plain one-step DQN target)", low=1, high=100)
    replay_capacity: int = parameter(100_000, "transitions the replay buffer keeps", low=1, high=MAX_REPLAY)
    target_sync_updates: int = parameter(100, "hard target sync period in updates (when target_tau is 0, and "
                                              "once the target acts)", low=1, high=10_000_000)
    target_tau: float = parameter(0.0, "> 0: Polyak-average the target after every update instead (until the "
                                       "target acts)", low=0.0, high=1.0)
    advantage_alpha: float = parameter(0.9, "advantage learning (Bellemare et al. 2016): the TD target minus "
                                            "alpha x the target network's gap between the best and the taken "
                                            "action, which widens the action gaps (0: plain Double DQN)",
                                       low=0.0, high=1.0)
    policy_network: str = parameter("target_after_check", "the weights that act, are checked and kept: online, "
                                                          "or target_after_check (online until a check of the "
                                                          "stage reached checks.target_acts_at, then the target "
                                                          "as a snapshot: synced to the checked weights there "
                                                          "and every target_sync_updates after)",
                                    choices=POLICY_NETWORKS)

    def __post_init__(self) -> None:
        _check_choice("dqn.policy_network", self.policy_network, POLICY_NETWORKS)
        _checked(self)


@dataclass(frozen=True)
class OptimisationConfig:
    """The gradient updates."""

    optimizer: str = parameter("adam", "the optimizer", choices=OPTIMIZERS)
    learning_rate: float = parameter(5e-4, "the optimizer's learning rate", above=0.0, high=1.0)
    learning_rate_drop: float = parameter(0.25, "factor on learning_rate once a stage's greedy check reached "
                                                "checks.learning_rate_drop_at (for the rest of the stage)",
                                          low=0.0, high=1.0)
    batch_size: int = parameter(512, "transitions per gradient update", low=1, high=65_536)
    learning_starts: int = parameter(1_000, "environment steps before the first update", low=0, high=MAX_REPLAY)
    updates_per_step: float = parameter(0.0625, "gradient updates per environment step (x batch_size: 32 samples "
                                                "per step)", above=0.0, high=64.0)
    grad_clip: float = parameter(10.0, "gradient norm clip", above=0.0, high=1e6)
    bf16_updates: bool = parameter(True, "the update's forward passes under bfloat16 autocast where the "
                                         "device has native bfloat16 (AMX / AVX-512 BF16 / CUDA), float32 "
                                         "elsewhere")

    def __post_init__(self) -> None:
        _check_choice("optimisation.optimizer", self.optimizer, OPTIMIZERS)
        _checked(self)


@dataclass(frozen=True)
class ExplorationConfig:
    """How training episodes explore: epsilon, the previous stage's roll-in and failed starts."""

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
    guide_loop_guard: bool = parameter(False, "the guide acts through a loop guard (a view it saw before in the "
                                              "episode gets its best action not yet tried there), so a guide that "
                                              "loops in a kitchen it does not know still hands over")
    failed_start_fraction: float = parameter(0.25, "share of training episodes that start where an episode of the "
                                                  "latest greedy check failed (its plan, layout and start pose), "
                                                  "explored at failed_start_epsilon at least (0: off)",
                                             low=0.0, high=1.0)
    failed_start_epsilon: float = parameter(0.1, "the least epsilon of an episode that starts where a check failed",
                                            low=0.0, high=1.0)

    def __post_init__(self) -> None:
        _checked(self)


@dataclass(frozen=True)
class CurriculumConfig:
    """The stages: their budgets and retries."""

    enabled: bool = parameter(True, "false: train the final stage from scratch with the whole budget (the "
                                    "paper's baseline)")
    stage_episodes: int = parameter(3_000, "a stage's episode budget (training and check episodes)", low=1,
                                    high=10_000_000)
    min_stage_episodes: int = parameter(300, "training episodes before a stage may exit on greedy success", low=0,
                                        high=10_000_000)
    stage_retries: int = parameter(2, "times a later stage that ends below checks.success_threshold starts again "
                                      "from the previous stage's checkpoint (the best attempt is kept)", low=0,
                                   high=100)

    def __post_init__(self) -> None:
        _checked(self)


@dataclass(frozen=True)
class CheckConfig:
    """The greedy checks: frozen weights, no exploration; they decide a stage's exit, the weights it
    keeps, the learning-rate drop and which network acts."""

    success_threshold: float = parameter(0.95, "greedy success over a check's episodes that ends a stage",
                                         low=0.0, high=1.0)
    success_window: int = parameter(100, "episodes of a greedy check", low=1, high=100_000)
    every: int = parameter(100, "training episodes between greedy checks (after curriculum.min_stage_episodes)",
                           low=1, high=10_000_000)
    confirm_episodes: int = parameter(300, "episodes a check that passes plays on with the same weights; the "
                                           "stage exits only if all its episodes together still pass (0: a "
                                           "check of success_window episodes decides)", low=0, high=100_000)
    loop_guard: bool = parameter(False, "check episodes act through a loop guard, as the policy node's "
                                        "loop_guard and icl evaluate --loop-guard do (the exit and the kept "
                                        "weights are judged as that policy)")
    cycle_stop: bool = parameter(True, "a check episode ends as failed once its situation comes back (the "
                                       "world's state, the task's progress and the model's input): a frozen "
                                       "greedy policy then repeats the cycle until task.maxtime, so the check's "
                                       "successes, and the transitions it feeds the replay buffer, are the same "
                                       "in fewer steps (not with loop_guard, whose choices depend on the past)")
    learning_rate_drop_at: float = parameter(0.85, "greedy success of a check that drops the learning rate by "
                                                   "optimisation.learning_rate_drop", low=0.0, high=1.0)
    target_acts_at: float = parameter(0.85, "greedy success of a check from which the target network acts (with "
                                            "dqn.policy_network target_after_check)", low=0.0, high=1.0)

    def __post_init__(self) -> None:
        _checked(self)


@dataclass(frozen=True)
class RunConfig:
    """Where a run writes, how often, and on what it runs (none of it changes what a run computes but
    ``n_envs``)."""

    exp_name: str = parameter("icl", "experiment name, part of the run folder's name (letters, digits, _ - .)")
    runs_dir: str = parameter("runs", "where run folders are made")
    checkpoint_every: int = parameter(500, "episodes between checkpoints (and one at each stage end)", low=1,
                                      high=10_000_000)
    final_eval_episodes: int = parameter(100, "greedy held-out episodes of every stage's text on the final model, "
                                              "for summary.json (0: none)", low=0, high=100_000)
    n_envs: int = parameter(8, "environments stepped together", low=1, high=256)
    torch_threads: int = parameter(0, "intra-op threads of torch (0: OMP_NUM_THREADS where set, else one per "
                                      "CPU)", low=0, high=MAX_TORCH_THREADS)
    device: str = parameter("auto", "auto (a GPU when torch sees one), cpu, cuda or cuda:N")

    def __post_init__(self) -> None:
        if not isinstance(self.exp_name, str) or not RUN_NAME.fullmatch(self.exp_name):
            raise ConfigError(f"run.exp_name must be a name of 1 to 64 letters, digits, '_', '-' or '.' (not "
                              f"starting with '.'), got {self.exp_name!r:.80}")
        if not isinstance(self.runs_dir, str) or not self.runs_dir or "\0" in self.runs_dir:
            raise ConfigError(f"run.runs_dir must be a folder path, got {self.runs_dir!r:.80}")
        _check_choice("run.device", self.device.partition(":")[0], DEVICES)
        _checked(self)


#: The groups of :class:`TrainConfig`, by field name.
GROUPS: dict[str, type] = {"task": TaskConfig, "encoder": EncoderConfig, "model": ModelConfig, "dqn": DQNConfig,
                           "optimisation": OptimisationConfig, "exploration": ExplorationConfig,
                           "curriculum": CurriculumConfig, "checks": CheckConfig, "reward": RewardConfig,
                           "run": RunConfig}


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (saved in the run folder and every checkpoint).

    Every field is a parameter of the trainer node too, read-only there: a run's config is fixed
    at its start.
    """

    seed: int = parameter(1, "seed of the run (start poses, exploration, network initialisation)", low=0,
                          high=2**32 - 1)
    task: TaskConfig = parameter(TaskConfig(), "what is trained, and where")
    encoder: EncoderConfig = parameter(EncoderConfig(), "the frozen visual encoder")
    model: ModelConfig = parameter(ModelConfig(), "the MDQN's shape")
    dqn: DQNConfig = parameter(DQNConfig(), "targets, replay and the target network")
    optimisation: OptimisationConfig = parameter(OptimisationConfig(), "the gradient updates")
    exploration: ExplorationConfig = parameter(ExplorationConfig(), "how training episodes explore")
    curriculum: CurriculumConfig = parameter(CurriculumConfig(), "the stages' budgets and retries")
    checks: CheckConfig = parameter(CheckConfig(), "the greedy checks")
    # reward (DESIGN.md): the paper's values with positive shaping; `--set reward.shaping=neutral`
    reward: RewardConfig = parameter(SHAPED_REWARD, "the reward the sim pays (the paper's values, positive "
                                                    "shaping)")
    run: RunConfig = parameter(RunConfig(), "outputs and where it runs")

    def __post_init__(self) -> None:
        for name, kind in GROUPS.items():
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"{name} must be a {kind.__name__}, got {getattr(self, name)!r:.80}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ConfigError(f"seed must be an int, got {self.seed!r:.80}")
        check_bounds(self, ConfigError)
        if self.encoder.name == "resnet18" and self.task.image_size < 32:
            raise ConfigError(f"resnet18 needs task.image_size >= 32, got {self.task.image_size}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict of every field, nested by group."""
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """The config as indented JSON (what the run folder's config.json holds)."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: Any) -> "TrainConfig":
        """Build a config from :meth:`to_dict` output, or from a flat config of older run folders and
        checkpoints (:data:`FLAT_KEYS`); an unknown key or a bad value is a ConfigError naming it."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"a train config must be a JSON object, got {type(data).__name__}")
        nested: dict[str, Any] = {}
        for key, value in data.items():
            if key in GROUPS and isinstance(value, Mapping):
                for inner, inner_value in value.items():
                    nested[f"{key}.{inner}"] = inner_value
            elif key in GROUPS and key not in FLAT_KEYS:
                raise ConfigError(f"config group {key!r} must be an object, got {type(value).__name__}")
            else:
                nested[FLAT_KEYS.get(key, key)] = value
        for removed in REMOVED_KEYS:
            nested.pop(removed, None)
        if nested.get("dqn.policy_network") == "target_after_drop":
            nested["dqn.policy_network"] = "target_after_check"
        return cls().replace(**{k: tuple(v) if isinstance(v, list) else v for k, v in nested.items()})

    def replace(self, **changes: Any) -> "TrainConfig":
        """A copy with some fields changed, named ``group.field`` (``replace(**{"checks.every": 50})``)
        or ``seed``; validated like a new config."""
        unknown = sorted(key for key in changes if key not in FIELD_NAMES and key not in GROUPS)
        if unknown:
            hints = [f"{key} (now {FLAT_KEYS[key]})" for key in unknown if key in FLAT_KEYS]
            known = f"seed and GROUP.FIELD, GROUP one of {', '.join(GROUPS)}"
            raise ConfigError(f"unknown config keys {unknown!r:.200}; " + (f"renamed: {', '.join(hints)}" if hints
                                                                         else f"known: {known}"))
        try:
            return replaced(self, changes)
        except ConfigError:
            raise
        except (ValueError, TypeError) as error:  # a group's own check (the reward's), or a wrong type
            raise ConfigError(str(error)) from None

    def fields(self) -> dict[str, Any]:
        """Every settable field (``seed`` and ``group.field``) with its value."""
        flat: dict[str, Any] = {"seed": self.seed}
        for name in GROUPS:
            group = getattr(self, name)
            flat.update({f"{name}.{f.name}": getattr(group, f.name) for f in dataclasses.fields(group)})
        return flat

    @classmethod
    def field_defaults(cls) -> dict[str, Any]:
        """Every settable field with the default preset's value."""
        return cls().fields()


#: Every settable field's name (``seed`` and ``group.field``).
FIELD_NAMES: frozenset[str] = frozenset(TrainConfig.field_defaults())

#: The flat keys of older run folders and checkpoints -> their ``group.field`` now.
FLAT_KEYS: dict[str, str] = {
    **{name: f"task.{name}" for name in ("instruction", "objects", "instructions", "heldout_pairs", "layout",
                                         "layouts", "image_size", "holdout_fraction", "maxtime")},
    "encoder": "encoder.name", "encoder_weights": "encoder.weights",
    **{name: f"encoder.{name}" for name in ("pretrain_frames", "pretrain_epochs", "pretrain_objective")},
    **{name: f"model.{name}" for name in ("max_tokens", "lstm_hidden", "hidden_sizes", "history_frames")},
    **{name: f"dqn.{name}" for name in ("gamma", "n_step", "replay_capacity", "target_sync_updates", "target_tau",
                                        "advantage_alpha", "policy_network")},
    **{name: f"optimisation.{name}" for name in ("optimizer", "learning_rate", "learning_rate_drop", "batch_size",
                                                 "learning_starts", "updates_per_step", "grad_clip",
                                                 "bf16_updates")},
    **{name: f"exploration.{name}" for name in ("epsilon_start", "epsilon_restart", "epsilon_end",
                                                "epsilon_decay_fraction", "guide_fraction", "guide_loop_guard",
                                                "failed_start_fraction", "failed_start_epsilon")},
    "curriculum": "curriculum.enabled",
    **{name: f"curriculum.{name}" for name in ("stage_episodes", "min_stage_episodes", "stage_retries")},
    "success_threshold": "checks.success_threshold", "success_window": "checks.success_window",
    "greedy_check_every": "checks.every", "check_confirm_episodes": "checks.confirm_episodes",
    "check_loop_guard": "checks.loop_guard", "check_cycle_stop": "checks.cycle_stop",
    "learning_rate_drop_at": "checks.learning_rate_drop_at",
    **{name: f"run.{name}" for name in ("exp_name", "runs_dir", "checkpoint_every", "final_eval_episodes",
                                        "n_envs", "torch_threads", "device")},
    "step_penalty": "reward.step_penalty", "stage_rewards": "reward.stage_rewards",
    "reward_scaling": "reward.scaling", "reward_shaping": "reward.shaping",
}
#: Keys of older configs for options that are gone; a saved config that has them loads without them
#: (at the values those runs used: off, or with their check transitions in the replay buffer).
REMOVED_KEYS: tuple[str, ...] = ("rehearsal_fraction", "rehearsal_capacity", "check_early_stop",
                                 "greedy_check_replay")


#: Named presets; ``icl train --preset NAME`` starts from one and applies the flags on top.
PRESETS: dict[str, TrainConfig] = {
    "default": TrainConfig(),
    "paper": TrainConfig().replace(**{
        "encoder.name": "resnet18", "task.image_size": 224, "optimisation.optimizer": "rmsprop",
        "optimisation.learning_rate": 1e-4, "dqn.gamma": 0.99, "dqn.n_step": 1, "optimisation.batch_size": 64,
        "optimisation.updates_per_step": 1.0, "dqn.target_sync_updates": 1_000, "dqn.target_tau": 0.0,
        "optimisation.bf16_updates": False, "optimisation.learning_rate_drop": 1.0,
        "exploration.epsilon_decay_fraction": 1.0, "curriculum.stage_episodes": 12_000,
        "curriculum.min_stage_episodes": 12_000, "exploration.epsilon_restart": 0.9, "reward": RewardConfig(),
        "exploration.guide_fraction": 0.0, "curriculum.stage_retries": 0, "dqn.advantage_alpha": 0.0,
        "exploration.failed_start_fraction": 0.0, "dqn.policy_network": "online",
    }),
}


def preset(name: str) -> TrainConfig:
    """The preset called ``name``; an unknown name is an error listing the known ones."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r:.80}; known: {', '.join(PRESETS)}")
    return PRESETS[name]

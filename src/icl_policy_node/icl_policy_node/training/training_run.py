"""Setting up, running and resuming one training run (what ``icl train`` and the ROS trainer share).

A run lives in ``<runs_dir>/ICLKitchen-v0__<exp_name>__<seed>__<unix time>/`` (CleanRL-style
name) with ``config.json``, ``metrics.csv``, ``tensorboard/``, ``curves/``, ``checkpoints/``, for the
``sim`` encoder pretrained on the fly ``encoder_sim.pt``, and when it is done ``summary.json``: the
stages, and every stage's text evaluated on the final model (forgetting: stage k's instruction after
the last stage, greedy, held-out poses, ``final_eval_episodes`` episodes each).
"""
from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import torch

from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_instruction_node.core.templates import DEFAULT_HELDOUT_PAIRS, pair_name
from icl_instruction_node.core.tokenizer import Vocabulary, build_vocabulary

from icl_common.core.atomic_files import write_text_atomically
from icl_policy_node.core.checkpoint import load_checkpoint
from icl_policy_node.core.devices import resolve_device, resolve_threads
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_policy_node.training.curriculum import heldout_pairs, training_layouts, training_plans
from icl_policy_node.core.encoders import FrozenEncoder, build_encoder, load_encoder
from icl_policy_node.training.pretrain import PretrainResult, pretrain_sim_encoder, save_encoder
from icl_policy_node.training.backend import EnvBackend
from icl_policy_node.training.replay_buffer import ReplayBuffer
from icl_policy_node.training.trainer import CurriculumTrainer, ProgressCallback
from icl_sim_node.core.env import ENV_ID
from icl_sim_node.core.layouts import get_layout
from icl_sim_node.core.world import WorldConfig

LOG = logging.getLogger("icl.train")
CONFIG_FILE = "config.json"
SUMMARY_FILE = "summary.json"
#: Fields a resumed run may change: where it runs, not what it computes.
RUNTIME_FIELDS: tuple[str, ...] = ("run.device", "run.torch_threads")

#: Builds the environment backend of a run from its config and frozen encoder.
BackendFactory = Callable[[TrainConfig, FrozenEncoder], EnvBackend]


class ResumeError(ValueError):
    """A run that cannot be resumed as asked; the message names the run and the reason."""


@dataclass(frozen=True)
class RunResult:
    """What a finished run produced."""

    run_dir: Path
    model_path: Path
    stages: list[dict[str, Any]]
    seconds: float
    #: every stage's text on the final model: {stage, text, episodes, success_rate, spl, mean_length, per_object}
    final_evaluations: list[dict[str, Any]]
    #: what the updates ran in: bfloat16 (``bf16_updates`` on a device with native bfloat16) or float32
    update_precision: str = "float32"

    def summary(self) -> dict[str, Any]:
        """What ``summary.json`` and ``icl train`` report."""
        return {"run_dir": str(self.run_dir), "model": str(self.model_path), "seconds": round(self.seconds, 1),
                "train_episodes": sum(stage["train_episodes"] for stage in self.stages),
                "check_episodes": sum(stage["check_episodes"] for stage in self.stages),
                "update_precision": self.update_precision, "stages": self.stages,
                "final_model_by_stage": self.final_evaluations}


def run_name(config: TrainConfig, unix_time: int | None = None) -> str:
    """``ICLKitchen-v0__<exp_name>__<seed>__<unix time>``."""
    return f"{ENV_ID}__{config.run.exp_name}__{config.seed}__{int(time.time()) if unix_time is None else unix_time}"


def vocabulary_for(plan: Plan, config: TrainConfig) -> Vocabulary:
    """The vocabulary of every stage text of every training plan (a held-out pair's words come from
    the other instructions that name them)."""
    return build_vocabulary([text for variant in training_plans(plan, config) for text in variant.stages])


def prepare_encoder(config: TrainConfig) -> tuple[FrozenEncoder, PretrainResult | None]:
    """The run's frozen encoder: from ``encoder_weights``, or (``sim`` without weights) pretrained now
    on frames of the training layouts (``pretrain_frames`` split across them)."""
    if config.encoder.name == "resnet18" or config.encoder.weights:
        return load_encoder(config.encoder.name, config.encoder.weights or None), None
    layouts = training_layouts(config)
    LOG.info("pretraining the sim encoder on %s (%d frames)", ", ".join(layouts), config.encoder.pretrain_frames)
    result = pretrain_sim_encoder(layouts, config.task.image_size, config.encoder.pretrain_frames, config.encoder.pretrain_epochs,
                                  config.seed, objective=config.encoder.pretrain_objective)
    LOG.info("sim encoder: %s", result.summary())
    return build_encoder("sim", result.state_dict), result


def _default_backend(config: TrainConfig, encoder: FrozenEncoder) -> EnvBackend:
    from icl_policy_node.training.inprocess_backend import InProcessBackend

    return InProcessBackend.from_config(config, encoder)


def evaluate_every_stage(model_path: Path, config: TrainConfig) -> list[dict[str, Any]]:
    """Each stage's text on the final model (greedy, held-out poses, ``final_eval_episodes`` each):
    how much of the earlier stages the last one kept."""
    from icl_policy_node.training.evaluate import evaluate_stages  # it builds on the policy and the backend

    if config.run.final_eval_episodes == 0:
        return []
    n_stages = parse_instruction(config.task.instruction).n_stages
    keys = ("stage", "stage_text", "episodes", "success_rate", "spl", "mean_length", "per_object")
    reports = evaluate_stages(model_path, range(1, n_stages + 1), config.run.final_eval_episodes, device=config.run.device)
    return [{key: value for key, value in report.to_dict().items() if key in keys} for report in reports]


def _run(trainer: CurriculumTrainer, backend: EnvBackend, started: float) -> RunResult:
    try:
        stages = trainer.train()
    finally:
        backend.close()
    model_path = trainer.checkpoint_dir / "model.pt"
    LOG.info("evaluating every stage's text on the final model (%d episodes each)", trainer.config.run.final_eval_episodes)
    result = RunResult(trainer.run_dir, model_path, stages, time.perf_counter() - started,
                       evaluate_every_stage(model_path, trainer.config), trainer.learner.precision)
    write_text_atomically(trainer.run_dir / SUMMARY_FILE, json.dumps(result.summary(), indent=2))
    return result


def resolve_config(config: TrainConfig) -> TrainConfig:
    """The run's config with what it leaves open filled in (what ``config.json`` saves): with
    ``instructions``, ``instruction`` becomes the set's first instruction (the checkpoint's plan)
    and ``objects`` () (the set names its objects); with ``instructions=templates`` and no
    ``heldout_pairs``, :data:`DEFAULT_HELDOUT_PAIRS`; with ``layouts`` that do not include
    ``layout``, ``layout`` becomes the first of them. Held-out pairs are written canonically."""
    changes: dict[str, Any] = {}
    if config.task.instructions:
        changes["task.objects"] = ()
        changes["task.instruction"] = training_plans(parse_instruction(config.task.instruction), config)[0].text
    if config.task.instructions == "templates" and not config.task.heldout_pairs:
        changes["task.heldout_pairs"] = ",".join(map(pair_name, DEFAULT_HELDOUT_PAIRS))
    elif config.task.heldout_pairs:
        changes["task.heldout_pairs"] = ",".join(map(pair_name, heldout_pairs(config)))
    layouts = training_layouts(config)
    if config.task.layout not in layouts:
        changes["task.layout"] = layouts[0]
    return config.replace(**changes)


def check_config(config: TrainConfig) -> tuple[TrainConfig, Plan]:
    """Refuse, before any work, what a run would only refuse later (after minutes of encoder
    pretraining): the world settings (layouts, image size), a bad instruction set or held-out pair,
    training instructions with different stages, an object a training layout lacks, a runs folder
    that is a file. A :class:`ConfigError` or :class:`InstructionError` names the problem.
    Returns the :func:`resolve_config` config and its instruction's plan."""
    config = resolve_config(config)
    plan = parse_instruction(config.task.instruction)
    try:
        plans = training_plans(plan, config)
    except InstructionError as error:
        raise ConfigError(f"the training objects {', '.join(config.task.objects)} cannot stand in for "
                          f"{plan.subtasks[0].object!r} in {plan.model_text!r}: {error}; train on the "
                          "instruction's own object with objects=() (icl train --objects '')") from None
    named = {name for variant in plans for subtask in variant.subtasks for name in subtask.names}
    for layout in training_layouts(config):
        _check_layout(layout, named, config)
    _check_sizes(config, plans)
    _check_runs_dir(Path(config.run.runs_dir))
    return config, plan


#: Largest config.json a resumed run reads (a real one is about 3 KB).
MAX_CONFIG_BYTES = 1 << 20
#: Largest replay buffer a run may preallocate (the machine has 24 GiB for everything).
MAX_REPLAY_BUFFER_BYTES = 8 << 30


def _check_sizes(config: TrainConfig, plans: tuple[Plan, ...]) -> None:
    """A :class:`ConfigError` for a network or replay buffer that would not fit the machine, before
    anything is allocated."""
    from icl_policy_node.core.encoders import ENCODER_FEATURES
    from icl_policy_node.core.feature_history import stacked_dim
    from icl_policy_node.core.model import ModelSizeError, check_model_size

    image = stacked_dim(ENCODER_FEATURES[config.encoder.name], config.model.history_frames)
    words = {word for plan in plans for word in plan.model_text.split()}
    try:  # the vocabulary is the run's words and a few specials: an upper bound of its size
        check_model_size(image, len(words) + 16, 50, max(plan.n_actions for plan in plans), config.model.lstm_hidden,
                         config.model.hidden_sizes)
    except ModelSizeError as error:
        raise ConfigError(str(error)) from None
    replay = ReplayBuffer.bytes_for(config.dqn.replay_capacity, image, config.model.max_tokens)
    if replay > MAX_REPLAY_BUFFER_BYTES:
        raise ConfigError(f"dqn.replay_capacity {config.dqn.replay_capacity} of {image} image features would take "
                          f"{replay / 2**30:.1f} GiB; at most {MAX_REPLAY_BUFFER_BYTES / 2**30:.0f} GiB")


def _check_runs_dir(runs_dir: Path) -> None:
    """A :class:`ConfigError` unless run folders can be made in ``runs_dir`` (made if missing)."""
    if runs_dir.exists() and not runs_dir.is_dir():
        raise ConfigError(f"runs folder {str(runs_dir)!r:.200} is not a folder")
    try:
        runs_dir.mkdir(parents=True, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=".probe-", dir=runs_dir))
    except OSError as error:
        raise ConfigError(f"cannot make run folders in {str(runs_dir)!r:.200}: {error.strerror or error}") from None


def _check_layout(layout: str, named: set[str], config: TrainConfig) -> None:
    """A :class:`ConfigError` if ``layout`` cannot be built with the config's world settings or lacks
    one of the ``named`` objects."""
    try:
        WorldConfig(layout=layout, image_size=config.task.image_size, seed=config.seed)
        present = get_layout(layout).objects
    except ValueError as error:
        raise ConfigError(str(error)) from None
    missing = sorted(named.difference(present))
    if missing:
        raise ConfigError(f"layout {layout!r} has no {', '.join(map(repr, missing))}; it has: {', '.join(present)}")


def start_run(config: TrainConfig, progress_callback: ProgressCallback | None = None, show_progress: bool = True,
              backend_factory: BackendFactory = _default_backend, run_dir: Path | None = None) -> RunResult:
    """Parse the instruction, build the encoder, create the run folder and train every stage."""
    started = time.perf_counter()
    resolve_device(config.run.device)  # a missing GPU fails before any work
    torch.set_num_threads(resolve_threads(config.run.torch_threads))
    config, plan = check_config(config)
    encoder, pretrained = prepare_encoder(config)
    run_dir = run_dir or Path(config.run.runs_dir) / run_name(config)
    try:
        run_dir.mkdir(parents=True, exist_ok=False)
    except OSError as error:
        raise ConfigError(f"cannot make the run folder {str(run_dir)!r}: {error.strerror or error}") from None
    write_text_atomically(run_dir / CONFIG_FILE, config.to_json())
    if pretrained is not None:
        save_encoder(run_dir / "encoder_sim.pt", pretrained, config.task.layouts or config.task.layout)
    backend = backend_factory(config, encoder)
    trainer = CurriculumTrainer(config, plan, backend, encoder, vocabulary_for(plan, config), run_dir,
                                progress_callback, show_progress)
    return _run(trainer, backend, started)


def saved_config(run_dir: Path) -> TrainConfig:
    """The config a run folder was started with."""
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise ResumeError(f"{str(run_dir)!r:.200} is not a run folder (no {CONFIG_FILE})")
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise ValueError(f"larger than {MAX_CONFIG_BYTES} bytes")
        return TrainConfig.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, RecursionError, OSError) as error:  # not JSON, too deep, a wrong type or value
        raise ResumeError(f"{str(path)!r:.200} is not a config this trainer can resume: {str(error):.300}") from None


def check_same_config(run_dir: Path, asked: dict[str, Any]) -> TrainConfig:
    """The run's saved config with the asked :data:`RUNTIME_FIELDS`, if every other value in ``asked``
    matches it; else a :class:`ResumeError`."""
    saved = saved_config(run_dir)
    runtime = {k: asked[k] for k in RUNTIME_FIELDS if k in asked}
    saved = saved.replace(**runtime)
    merged = saved.replace(**asked)
    before = saved.fields()
    differing = {k: (before[k], v) for k, v in merged.fields().items() if before[k] != v}
    if differing:
        details = "; ".join(f"{k}: run has {old!r}, asked {new!r}" for k, (old, new) in sorted(differing.items()))
        raise ResumeError(f"cannot resume {str(run_dir)!r} with a different config ({details})")
    return saved


def resume_run(run_dir: Path, asked: dict[str, Any] | None = None, progress_callback: ProgressCallback | None = None,
               show_progress: bool = True, backend_factory: BackendFactory = _default_backend) -> RunResult:
    """Continue a killed run from ``checkpoints/latest.pt`` (the replay buffer starts empty again)."""
    started = time.perf_counter()
    run_dir = Path(run_dir)
    config = check_same_config(run_dir, asked or {})
    latest = run_dir / "checkpoints" / "latest.pt"
    if not latest.is_file():
        raise ResumeError(f"run {str(run_dir)!r} has no checkpoint to resume from ({latest} is missing)")
    device = resolve_device(config.run.device)
    checkpoint = load_checkpoint(latest, map_location=device)
    torch.set_num_threads(resolve_threads(config.run.torch_threads))
    plan = Plan.from_dict(checkpoint.plan)
    encoder = build_encoder(checkpoint.encoder_name, checkpoint.encoder_state)
    backend = backend_factory(config, encoder)
    trainer = CurriculumTrainer(config, plan, backend, encoder, Vocabulary.from_dict(checkpoint.vocabulary), run_dir,
                                progress_callback, show_progress)
    trainer.restore(checkpoint)
    LOG.info("resuming %s after episode %d", run_dir, trainer.progress.episodes)
    return _run(trainer, backend, started)

"""The incremental-curriculum DQN trainer, independent of where the environment runs.

One readable loop over the stages (:meth:`CurriculumTrainer.train`); its seams are modules of their
own: the backend it steps (:mod:`~icl_policy_node.training.backend`), the rollout that plays every
episode (:mod:`~icl_policy_node.training.rollout`), the greedy check that decides a stage's exit,
its kept weights, the learning-rate drop, the acting network and retries
(:mod:`~icl_policy_node.training.checks`), the learner (:mod:`~icl_policy_node.training.dqn`), the
previous stage's guide (:mod:`~icl_policy_node.training.guide`) and the stages themselves
(:mod:`~icl_policy_node.training.curriculum`).

Stage k starts from stage k-1's weights (the action head grows, trained rows kept), with a fresh
replay buffer and epsilon restarting (``exploration.epsilon_restart``). A share of a later stage's
training episodes is rolled in by the previous stage's kept weights (``exploration.guide_fraction``),
and a share starts again where an episode of the latest check failed
(``exploration.failed_start_fraction``). A stage ends on its budget (training and check episodes)
or when a check passes. The trainer writes ``metrics.csv`` (one row per training episode),
``checks.csv`` (one row per greedy check), TensorBoard scalars, ``curves/stage<k>.png`` and
checkpoints into the run folder, and calls an optional progress callback after every training
episode. Ctrl-C saves ``latest.pt`` and raises :class:`TrainingInterrupted`.
"""
from __future__ import annotations

import json
import logging
import random
import time
from collections import deque
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm import tqdm

from icl_instruction_node.core.plan import Plan
from icl_instruction_node.core.tokenizer import Vocabulary

from icl_policy_node.core.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from icl_policy_node.core.devices import resolve_device
from icl_policy_node.core.encoders import FrozenEncoder
from icl_policy_node.core.loop_guard import LoopGuard
from icl_policy_node.core.model import build_q_network
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training.backend import EnvBackend
from icl_policy_node.training.checks import GreedyCheck
from icl_policy_node.training.curriculum import Stage, SuccessWindow, build_stages, epsilon_at, training_layouts
from icl_policy_node.training.dqn import DQNLearner, NonFiniteLossError
from icl_policy_node.training.guide import StageGuide, load_stage_guide
from icl_policy_node.training.history_backend import with_feature_history
from icl_policy_node.training.metrics import MetricsLogger, plot_stage_curve, read_metrics
from icl_policy_node.training.progress import Progress
from icl_policy_node.training.replay_buffer import ReplayBuffer
from icl_policy_node.training.rollout import Episode, Rollout

LOG = logging.getLogger("icl.train")

#: Called after every finished episode with {stage, episode, success_rate, epsilon, sps, ...}.
ProgressCallback = Callable[[dict[str, Any]], None]


class TrainingError(RuntimeError):
    """Training had to stop (e.g. a NaN loss); the message says where and what was kept."""


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped training; ``latest.pt`` was saved at the interrupt (``run_dir``: what to resume)."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(str(run_dir))
        self.run_dir = run_dir


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class CurriculumTrainer:
    """Trains the MDQN through the stages of one instruction (see the module docstring)."""

    def __init__(self, config: TrainConfig, plan: Plan, backend: EnvBackend, encoder: FrozenEncoder,
                 vocabulary: Vocabulary, run_dir: Path, progress_callback: ProgressCallback | None = None,
                 show_progress: bool = True) -> None:
        if backend.feature_dim != encoder.feature_dim:
            raise ValueError(f"backend gives {backend.feature_dim}-d features, encoder makes {encoder.feature_dim}-d")
        seed_everything(config.seed)
        self.config, self.plan, self.encoder, self.vocabulary = config, plan, encoder, vocabulary
        self.backend = with_feature_history(backend, config.model.history_frames)
        self.run_dir, self.progress_callback, self.show_progress = Path(run_dir), progress_callback, show_progress
        self.stages = build_stages(plan, config)
        self.layouts = training_layouts(config)
        self.stage_tokens = [np.stack([vocabulary.encode(p.model_text, config.model.max_tokens) for p in stage.plans])
                             for stage in self.stages]
        self.device = resolve_device(config.run.device)
        self.encoder.to(self.device)
        self.learner = self._new_learner(self.stages[0].n_actions)
        self.rng = np.random.default_rng(config.seed)
        self.rollout = Rollout(self.backend, config.task.maxtime, config.dqn.n_step, config.dqn.gamma,
                               encoder.feature_dim, self.rng)
        self.progress = Progress()
        self.guide: StageGuide | None = None  # the current stage's, with exploration.guide_fraction > 0
        self._resumed_after: tuple[int, int] | None = None  # (training, check) episodes at the checkpoint
        self._session_start, self._wall_at_start = time.perf_counter(), 0.0

    def _q_network(self, n_actions: int) -> torch.nn.Module:
        """A freshly initialised MDQN of ``n_actions`` actions, shaped by the run's config."""
        return build_q_network(self.backend.feature_dim, self.vocabulary.embedding_matrix(), n_actions,
                               self.config.model.lstm_hidden, self.config.model.hidden_sizes)

    def _new_learner(self, n_actions: int) -> DQNLearner:
        """A learner with a freshly initialised MDQN of ``n_actions`` actions."""
        return DQNLearner.from_config(self._q_network(n_actions), self.config, self.device)

    @property
    def checkpoint_dir(self) -> Path:
        """Where checkpoints go: ``latest.pt`` (resume), ``stage<k>.pt`` and ``model.pt`` (final)."""
        return self.run_dir / "checkpoints"

    def restore(self, checkpoint: Checkpoint) -> None:
        """Continue from a checkpoint's training state (weights, optimizer, progress, RNGs)."""
        state = checkpoint.training_state
        if not state:
            raise TrainingError("the checkpoint has no training state to resume from")
        self.learner.grow_actions(checkpoint.n_actions)
        self.learner.load_state_dict(state["learner"])
        self.progress = Progress(**json.loads(state["progress"]))
        self.rng.bit_generator.state = json.loads(state["numpy_rng"])
        torch.set_rng_state(state["torch_rng"])
        self._resumed_after = (self.progress.episodes, self.progress.check_episodes)
        self._wall_at_start = self.progress.wall_time

    def train(self) -> list[dict[str, Any]]:
        """Train every remaining stage; returns one summary dict per stage. Ctrl-C saves ``latest.pt``
        first and raises :class:`TrainingInterrupted`."""
        LOG.info("training %s in %d stage(s); updates in %s; config:\n%s", self.plan.text, len(self.stages),
                 self.learner.precision, self.config.to_json())
        self._session_start = time.perf_counter()
        logger = MetricsLogger(self.run_dir, self._resumed_after)
        try:
            while self.progress.stage_position < len(self.stages):
                self._train_stage(self.stages[self.progress.stage_position], logger)
        except KeyboardInterrupt:
            logger.flush()
            self._save("latest.pt", self.stages[min(self.progress.stage_position, len(self.stages) - 1)].index)
            raise TrainingInterrupted(self.run_dir) from None
        finally:
            logger.close()
        return self.progress.stage_results

    def _start_episode(self, stage: Stage, env: int, start_index: int, training: bool = True) -> Episode:
        """An episode of one of the stage's plans in one of the training layouts, both drawn uniformly
        (a run with one layout draws none: the backend's own). A ``training`` one starts, with
        probability ``failed_start_fraction``, where one of the latest check's episodes failed (the
        same plan, layout and start seed), and is otherwise guided with probability ``guide_fraction``
        once the stage has a guide; a check episode acts through a loop guard or stops at a cycle."""
        explore, checks, failed_starts = self.config.exploration, self.config.checks, self.progress.failed_starts
        again = (training and explore.failed_start_fraction > 0 and bool(failed_starts)
                 and bool(self.rng.random() < explore.failed_start_fraction))
        if again:
            start = failed_starts[int(self.rng.integers(len(failed_starts)))]
        else:
            layout = self.layouts[int(self.rng.integers(len(self.layouts)))] if len(self.layouts) > 1 else None
            start = [int(self.rng.integers(len(stage.plans))), layout, int(self.rng.integers(2**31))]
        plan_index, layout, seed = start
        features, info = self.backend.reset(env, stage.plans[plan_index], seed, layout)
        guided = (training and not again and self.guide is not None
                  and bool(self.rng.random() < explore.guide_fraction))
        episode = Episode(start_index, layout or self.layouts[0], start,
                          self.stage_tokens[self.progress.stage_position][plan_index], features,
                          int(info.get("shortest_path_length", 0)), explore.failed_start_epsilon if again else 0.0,
                          guided, guided, LoopGuard() if guided and explore.guide_loop_guard else None,
                          LoopGuard() if not training and checks.loop_guard else None)
        if not training and not checks.loop_guard and checks.cycle_stop:
            episode.watch_cycles(info)
        return episode

    def _stage_guide(self) -> StageGuide | None:
        """The guide of a later stage (``guide_fraction`` > 0): the previous stage's checkpoint, frozen."""
        position = self.progress.stage_position
        if not self.config.exploration.guide_fraction or position == 0:
            return None
        return load_stage_guide(self.checkpoint_dir, self.stages[position - 1], self.stage_tokens[position - 1],
                                self._q_network, self.device, self.encoder.feature_dim)

    def _fresh_episodes(self, stage: Stage, first_index: int) -> list[Episode]:
        """New training episodes in every environment (start indices from ``first_index``)."""
        self.rollout.restart()
        return [self._start_episode(stage, env, first_index + env) for env in range(self.backend.n_envs)]

    def _train_stage(self, stage: Stage, logger: MetricsLogger) -> None:
        config, progress, n_envs = self.config, self.progress, self.backend.n_envs
        self.learner.grow_actions(stage.n_actions)
        self.learner.allow_actions(stage.action_ids)
        self.guide = self._stage_guide()
        replay = ReplayBuffer(config.dqn.replay_capacity, self.backend.feature_dim, config.model.max_tokens,
                              seed=int(self.rng.integers(2**31)))
        window = SuccessWindow(config.checks.success_window, progress.success_history)
        episodes, started = self._fresh_episodes(stage, 0), n_envs
        check = GreedyCheck(config, stage, self.learner, max(stage.min_episodes, progress.stage_episodes))
        losses: deque[float] = deque(maxlen=100)
        stage_start, steps_at_start, update_credit = time.perf_counter(), progress.env_steps, 0.0
        bar = tqdm(total=stage.episode_budget, initial=progress.stage_played, desc=stage.name,
                   disable=not self.show_progress, dynamic_ncols=True)
        try:
            while not check.stage_done(progress.stage_played):
                if check.due(progress.stage_episodes):
                    played = progress.stage_played
                    self._check(stage, check, replay, logger)
                    bar.update(progress.stage_played - played)
                    for episode in episodes:
                        window.abandon(episode.start_index)
                    episodes, started = self._fresh_episodes(stage, started), started + n_envs
                    continue
                epsilon = epsilon_at(progress.stage_episodes, stage, config, progress.stage_position == 0)
                results = self.rollout.step(episodes, list(range(n_envs)), check.actor(), epsilon, replay, self.guide)
                progress.env_steps += n_envs
                update_credit += n_envs * config.optimisation.updates_per_step
                while len(replay) >= max(config.optimisation.learning_starts, 1) and update_credit >= 1.0:
                    losses.append(self._update(replay, stage))
                    update_credit -= 1.0
                sps = (progress.env_steps - steps_at_start) / max(1e-9, time.perf_counter() - stage_start)
                for env, result in results.items():
                    if result is None:
                        continue
                    if progress.stage_played < stage.episode_budget:
                        row = self._finish_episode(stage, episodes[env], result.success, epsilon, losses, sps, window)
                        logger.log_episode(row, window.rate)
                        bar.update(1)
                        bar.set_postfix(success=f"{window.rate:.2f}", eps=f"{epsilon:.2f}", sps=f"{sps:.0f}")
                        if progress.episodes % config.run.checkpoint_every == 0:
                            logger.flush()
                            self._save("latest.pt", stage.index)
                    episodes[env] = self._start_episode(stage, env, started)
                    started += 1
        finally:
            bar.close()
        greedy, seconds = check.kept(), time.perf_counter() - stage_start
        if check.retry_wanted(greedy, progress.stage_position, len(progress.earlier_attempts)):
            self._retry(stage, greedy, seconds)
            return
        self._end_stage(stage, window, check.best_attempt(greedy, progress.earlier_attempts, self.checkpoint_dir),
                        seconds, logger)

    def _check(self, stage: Stage, check: GreedyCheck, replay: ReplayBuffer, logger: MetricsLogger) -> None:
        """Play a greedy check, count and log it, and let it decide what its result decides."""
        progress = self.progress
        rate, played, steps, progress.failed_starts = check.run(
            self.rollout, lambda env: self._start_episode(stage, env, 0, training=False),
            stage.episode_budget - progress.stage_played, replay)
        progress.env_steps += steps
        progress.stage_check_episodes += played
        progress.check_episodes += played
        logger.log_check(progress.check_row(stage, played, rate, steps, self._wall_time()), progress.episodes)
        LOG.info("%s after %d episodes: greedy success %.3f over %d episodes", stage.name, progress.stage_episodes,
                 rate, played)
        check.after(rate, progress.stage_episodes)

    def _retry(self, stage: Stage, greedy: float | None, seconds: float) -> None:
        """Start the stage again from the previous stage's checkpoint (weights, target and optimizer;
        a new stretch of the run's random streams), after saving this attempt's kept weights as
        ``stage<k>_attempt<a>.pt``."""
        progress = self.progress
        saved = self._save(f"{stage.name}_attempt{progress.attempt}.pt", stage.index)
        progress.earlier_attempts.append({"greedy_success": greedy, "checkpoint": saved.name,
                                          "episodes": progress.stage_played, "train_episodes": progress.stage_episodes,
                                          "check_episodes": progress.stage_check_episodes,
                                          "seconds": round(seconds, 1)})
        previous_stage = self.stages[progress.stage_position - 1].name
        LOG.info("%s: attempt %d missed %.2f (best check %s); retrying from %s.pt", stage.name, progress.attempt - 1,
                 self.config.checks.success_threshold, greedy, previous_stage)
        previous = load_checkpoint(self.checkpoint_dir / f"{previous_stage}.pt", map_location=self.device)
        self.learner = self._new_learner(previous.n_actions)
        self.learner.load_state_dict(previous.training_state["learner"])
        progress.restart_stage()
        self._save("latest.pt", stage.index)

    def _update(self, replay: ReplayBuffer, stage: Stage) -> float:
        """One update on ``batch_size`` transitions of the stage."""
        try:
            loss = self.learner.update(replay.sample(self.config.optimisation.batch_size))
        except NonFiniteLossError as error:
            latest = self.checkpoint_dir / "latest.pt"
            kept = f"last good checkpoint: {latest}" if latest.exists() else "no checkpoint was saved yet"
            raise TrainingError(f"{stage.name} stopped: {error}; {kept}") from None
        self.progress.updates = self.learner.updates
        return loss

    def _finish_episode(self, stage: Stage, episode: Episode, success: bool, epsilon: float,
                        losses: deque[float], sps: float, window: SuccessWindow) -> dict[str, Any]:
        """Count a finished training episode; its metrics.csv row."""
        progress = self.progress
        window.add(episode.start_index, success)
        progress.count_episode(window.outcomes)
        if self.progress_callback is not None:
            self.progress_callback(progress.report(stage, self.plan.n_stages, window.rate, epsilon, sps))
        return progress.episode_row(stage, episode, success, episode.epsilon(epsilon),
                                    float(np.mean(losses)) if losses else "", sps, self._wall_time())

    def _end_stage(self, stage: Stage, window: SuccessWindow, greedy: float | None, seconds: float,
                   logger: MetricsLogger) -> None:
        """Record the finished stage, plot its curve and save its checkpoints."""
        progress = self.progress
        result = progress.stage_result(stage, window.rate, greedy, seconds)
        LOG.info("finished %s: %s", stage.name, json.dumps(result))
        progress.finish_stage(result)
        logger.flush()
        rows = [row for row in read_metrics(logger.csv_path) if row["stage"] == stage.index + 1]
        plot_stage_curve(rows, f"{stage.name}: {stage.plans[0].text}", self.run_dir / "curves" / f"{stage.name}.png",
                         self.config.checks.success_window)
        self._save(f"{stage.name}.pt", stage.index)
        self._save("latest.pt", stage.index)
        if progress.stage_position == len(self.stages):
            self._save("model.pt", stage.index)

    def _wall_time(self) -> float:
        return self._wall_at_start + time.perf_counter() - self._session_start

    def _save(self, name: str, stage_index: int) -> Path:
        self.progress.wall_time = self._wall_time()
        training_state = {"learner": self.learner.state_dict(), "progress": json.dumps(asdict(self.progress)),
                          "numpy_rng": json.dumps(self.rng.bit_generator.state), "torch_rng": torch.get_rng_state()}
        checkpoint = Checkpoint(self.config, self.vocabulary.to_dict(), self.plan.to_dict(), stage_index,
                                self.learner.online.n_actions, self.encoder.name, self.encoder.state_dict(),
                                self.learner.online.state_dict(), training_state)
        return save_checkpoint(self.checkpoint_dir / name, checkpoint)

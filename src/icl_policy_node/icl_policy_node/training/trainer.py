"""The incremental-curriculum DQN trainer, independent of where the environment runs.

The trainer talks to an :class:`EnvBackend`: ``n_envs`` environments that it resets with a plan
and steps one action at a time, and that return frozen image *features* (never images). The
in-process backend (:mod:`icl_policy_node.training.inprocess_backend`) steps ``icl_sim_node`` worlds directly; a
ROS backend can step a sim node over topics and services behind the same interface.

Stage k starts from stage k-1's weights (the action head grows, trained rows kept), with a
fresh replay buffer and epsilon restarting (``epsilon_restart``). With ``rehearsal_fraction`` > 0
each finished stage keeps the states of its last ``rehearsal_capacity`` transitions and the
Q-values its checked weights gave them; that share of every later minibatch's rows keeps those
Q-values by distillation (saved as ``rehearsal.npz`` in the run folder, for resume). With
``guide_fraction`` > 0 the previous stage's kept weights roll in that share of a later stage's
training episodes (:mod:`icl_policy_node.training.guide`). With ``failed_start_fraction`` > 0 that
share of the training episodes starts again where an episode of the stage's latest greedy check
failed (its plan, layout and start seed; prioritised level replay on start states), exploring at
``failed_start_epsilon`` at least, so the loops a frozen greedy policy falls into get explored
where they happen.
A stage ends on its budget or when a greedy check (frozen weights, ``success_window`` episodes,
then ``check_confirm_episodes`` more once those pass) reaches ``success_threshold`` over all its
episodes; one that runs out of budget keeps the weights of its best greedy check. The budget counts every
episode the agent plays: training episodes and greedy-check episodes. The trainer writes
``metrics.csv`` (one row per training episode), ``checks.csv`` (one row per greedy check),
TensorBoard scalars, ``curves/stage<k>.png`` and checkpoints into the run folder, and calls an
optional progress callback with a JSON-able dict after every training episode.
"""
from __future__ import annotations

import copy
import json
import logging
import random
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np
import torch
from tqdm import tqdm

from icl_instruction_node.core.plan import Plan
from icl_instruction_node.core.tokenizer import Vocabulary

from icl_policy_node.core.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from icl_policy_node.core.devices import resolve_device
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training.curriculum import (Stage, SuccessWindow, acts_with_target, build_stages, epsilon_at,
                                                  learning_rate_at, passes, stage_done, training_layouts)
from icl_policy_node.training.dqn import DQNLearner, NonFiniteLossError
from icl_policy_node.core.feature_history import newest_frame
from icl_policy_node.core.loop_guard import CycleWatch, LoopGuard, guard_rows
from icl_policy_node.training.guide import StageGuide
from icl_policy_node.training.history_backend import with_feature_history
from icl_policy_node.core.encoders import FrozenEncoder
from icl_policy_node.training.metrics import MetricsLogger, plot_stage_curve, read_metrics
from icl_policy_node.core.model import build_q_network
from icl_policy_node.training.replay_buffer import NStepAccumulator, RehearsalMemory, ReplayBuffer

LOG = logging.getLogger("icl.train")

#: Called after every finished episode with {stage, episode, success_rate, epsilon, sps, ...}.
ProgressCallback = Callable[[dict[str, Any]], None]


@dataclass(frozen=True)
class StepResult:
    """What a backend returns for one action in one environment."""

    features: np.ndarray  # frozen image features of the new state (feature_dim,)
    reward: float
    terminated: bool  # the task succeeded or failed for good (not a time limit)
    success: bool
    info: dict[str, Any] = field(default_factory=dict)


class EnvBackend(Protocol):
    """``n_envs`` environments that take a plan, step one action and give back frozen features."""

    n_envs: int
    feature_dim: int

    def reset(self, env: int, plan: Plan, seed: int, layout: str | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode of ``plan`` in environment ``env`` (start pose drawn from ``seed``), in
        ``layout`` (None: the backend's own; a run with several training layouts names one each time)."""
        ...

    def step(self, env: int, action: int) -> StepResult:
        """Apply ``action`` in environment ``env``; the trainer handles the ``maxtime`` limit."""
        ...

    def close(self) -> None:
        """Release the environments."""
        ...


class TrainingError(RuntimeError):
    """Training had to stop (e.g. a NaN loss); the message says where and what was kept."""


@dataclass
class Progress:
    """Where the run is; JSON-able and saved in every checkpoint for ``--resume``."""

    stage_position: int = 0  # index into the run's stage list
    stage_episodes: int = 0  # training episodes of the current stage
    stage_check_episodes: int = 0  # greedy-check episodes of the current stage
    episodes: int = 0  # training episodes of the run
    check_episodes: int = 0  # greedy-check episodes of the run
    env_steps: int = 0
    updates: int = 0
    wall_time: float = 0.0
    success_history: list[bool] = field(default_factory=list)
    stage_results: list[dict[str, Any]] = field(default_factory=list)
    #: the current stage's attempts that missed the threshold and were retried (``stage_retries``):
    #: {greedy_success, checkpoint (its kept weights), episodes, train_episodes, check_episodes, seconds}
    earlier_attempts: list[dict[str, Any]] = field(default_factory=list)
    #: the starts (plan index, layout or None, start seed) of the latest check's failed episodes,
    #: which ``failed_start_fraction`` of the training episodes start from again
    failed_starts: list[list[Any]] = field(default_factory=list)

    @property
    def stage_played(self) -> int:
        """Every episode of the current stage, training and checks (what its budget counts)."""
        return self.stage_episodes + self.stage_check_episodes

    @property
    def attempt(self) -> int:
        """The current stage's attempt, 1-based (above 1 only after ``stage_retries``)."""
        return len(self.earlier_attempts) + 1

    def restart_stage(self) -> None:
        """Zero the current stage's counters: a new stage, or a new attempt of one."""
        self.stage_episodes = self.stage_check_episodes = 0
        self.success_history = []
        self.failed_starts = []


@dataclass
class _Episode:
    start_index: int  # episodes started before it in this stage (and session)
    layout: str
    start: list[Any]  # what reset it: (index of the stage's plan, layout or None, start seed)
    tokens: np.ndarray
    features: np.ndarray
    guided: bool = False  # the previous stage rolled it in (``guide_fraction``)
    guiding: bool = False  # the guide still acts
    guide_guard: LoopGuard | None = None  # the guide's loop guard (``guide_loop_guard``)
    policy_guard: LoopGuard | None = None  # the stage policy's in a greedy check (``check_loop_guard``)
    cycle: CycleWatch | None = None  # a greedy check's, with ``check_cycle_stop``
    failed_start: bool = False  # it starts where a check episode failed (``failed_start_fraction``)
    trail: list[tuple] = field(default_factory=list)  # its steps: (features, tokens, action, reward, next features)
    steps: int = 0
    total_reward: float = 0.0

    @property
    def plan_index(self) -> int:
        """Which of the stage's plans it plays."""
        return self.start[0]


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
        self.config = config
        self.plan = plan
        self.backend = with_feature_history(backend, config.history_frames)
        self.encoder = encoder
        self.vocabulary = vocabulary
        self.run_dir = Path(run_dir)
        self.progress_callback = progress_callback
        self.show_progress = show_progress
        self.stages = build_stages(plan, config)
        self.layouts = training_layouts(config)
        self.stage_tokens = [np.stack([vocabulary.encode(p.model_text, config.max_tokens) for p in stage.plans])
                             for stage in self.stages]
        self.device = resolve_device(config.device)
        self.encoder.to(self.device)
        self.learner = self._new_learner(self.stages[0].n_actions)
        self.policy_is_target = acts_with_target(None, config)
        self.rng = np.random.default_rng(config.seed)
        self.progress = Progress()
        self.rehearsal = RehearsalMemory(seed=config.seed)
        self.guide: StageGuide | None = None  # the current stage's, with guide_fraction > 0
        self._resumed_after: tuple[int, int] | None = None  # (training, check) episodes at the checkpoint
        self._session_start = time.perf_counter()
        self._wall_at_start = 0.0

    def _q_network(self, n_actions: int) -> torch.nn.Module:
        """A freshly initialised MDQN of ``n_actions`` actions, shaped by the run's config."""
        return build_q_network(self.backend.feature_dim, self.vocabulary.embedding_matrix(), n_actions,
                               self.config.lstm_hidden, self.config.hidden_sizes)

    def _new_learner(self, n_actions: int) -> DQNLearner:
        """A learner with a freshly initialised MDQN of ``n_actions`` actions."""
        config = self.config
        return DQNLearner(self._q_network(n_actions), config.optimizer, config.learning_rate, config.grad_clip,
                          config.target_sync_updates, target_tau=config.target_tau, device=self.device,
                          bf16=config.bf16_updates, advantage_alpha=config.advantage_alpha)

    @property
    def update_precision(self) -> str:
        """``bfloat16`` where ``bf16_updates`` found native bfloat16 on the device, else ``float32``."""
        return "bfloat16" if self.learner.bf16 else "float32"

    @property
    def rehearsal_path(self) -> Path:
        """Where the transitions kept for rehearsal are saved (with ``rehearsal_fraction`` > 0)."""
        return self.run_dir / "rehearsal.npz"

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
        if self.config.rehearsal_fraction > 0 and self.rehearsal_path.is_file():
            self.rehearsal.load(self.rehearsal_path, before_stage=self.progress.stage_position)
        self._wall_at_start = self.progress.wall_time

    def train(self) -> list[dict[str, Any]]:
        """Train every remaining stage; returns one summary dict per stage."""
        LOG.info("training %s in %d stage(s); updates in %s; config:\n%s", self.plan.text, len(self.stages),
                 self.update_precision, self.config.to_json())
        self._session_start = time.perf_counter()
        logger = MetricsLogger(self.run_dir, self._resumed_after)
        try:
            while self.progress.stage_position < len(self.stages):
                self._train_stage(self.stages[self.progress.stage_position], logger)
        finally:
            logger.close()
        return self.progress.stage_results

    def _start_episode(self, stage: Stage, env: int, start_index: int, training: bool = True) -> _Episode:
        """An episode of one of the stage's plans in one of the training layouts, both drawn uniformly
        (a run with one layout draws none: the backend's own); a ``training`` one starts with
        probability ``failed_start_fraction`` where one of the latest check's episodes failed (the same
        plan, layout and start seed, so the same start), exploring at ``failed_start_epsilon`` at
        least, and is otherwise guided with probability ``guide_fraction`` once the stage has a guide."""
        config, failed_starts = self.config, self.progress.failed_starts
        again = (training and config.failed_start_fraction > 0 and bool(failed_starts)
                 and bool(self.rng.random() < config.failed_start_fraction))
        if again:
            start = failed_starts[int(self.rng.integers(len(failed_starts)))]
        else:
            layout = self.layouts[int(self.rng.integers(len(self.layouts)))] if len(self.layouts) > 1 else None
            start = [int(self.rng.integers(len(stage.plans))), layout, int(self.rng.integers(2**31))]
        plan_index, layout, seed = start
        features, info = self.backend.reset(env, stage.plans[plan_index], seed, layout)
        tokens = self.stage_tokens[self.progress.stage_position][plan_index]
        guided = (training and not again and self.guide is not None
                  and bool(self.rng.random() < config.guide_fraction))
        guide_guard = LoopGuard() if guided and config.guide_loop_guard else None
        policy_guard = LoopGuard() if not training and config.check_loop_guard else None
        cycle = None
        if not training and policy_guard is None and config.check_cycle_stop:
            cycle = CycleWatch()
            cycle.after_step(info, features, 0)
        return _Episode(start_index, layout or self.layouts[0], start, tokens, features, guided, guided, guide_guard,
                        policy_guard, cycle, again)

    def _stage_guide(self, stage: Stage) -> StageGuide | None:
        """The guide of a later stage (``guide_fraction`` > 0): the previous stage's checkpoint, frozen."""
        position = self.progress.stage_position
        if not self.config.guide_fraction or position == 0:
            return None
        previous = self.stages[position - 1]
        checkpoint = load_checkpoint(self.checkpoint_dir / f"{previous.name}.pt", map_location=self.device)
        network = self._q_network(checkpoint.n_actions)
        network.load_state_dict(checkpoint.model_state)
        allowed = np.zeros(checkpoint.n_actions, dtype=bool)
        allowed[list(previous.action_ids)] = True
        network = network.to(self.device).eval()
        # plan i of every stage is the first subtasks of the same instruction, so the previous
        # stage's tokens of plan i are its text for this stage's plan i; frozen, so encoded once
        with torch.inference_mode():
            text = network.text_features(torch.as_tensor(self.stage_tokens[position - 1], device=self.device))
        return StageGuide(network, allowed, previous.index + 1, text, self.encoder.feature_dim)

    def _train_stage(self, stage: Stage, logger: MetricsLogger) -> None:
        config, progress, n_envs = self.config, self.progress, self.backend.n_envs
        self.learner.grow_actions(stage.n_actions)
        self.learner.allow_actions(stage.action_ids)
        self.guide = self._stage_guide(stage)
        replay = ReplayBuffer(config.replay_capacity, self.backend.feature_dim, config.max_tokens,
                              seed=int(self.rng.integers(2**31)))
        window = SuccessWindow(config.success_window, progress.success_history)
        n_step, episodes = self._fresh_episodes(stage, 0)
        started, greedy, next_check = n_envs, None, max(stage.min_episodes, progress.stage_episodes)
        best: tuple[float, dict[str, torch.Tensor]] | None = None  # best greedy check: (success, weights)
        self._choose_policy_network(None)
        losses: deque[float] = deque(maxlen=100)
        stage_start, steps_at_start, update_credit = time.perf_counter(), progress.env_steps, 0.0
        bar = tqdm(total=stage.episode_budget, initial=progress.stage_played, desc=stage.name,
                   disable=not self.show_progress, dynamic_ncols=True)
        try:
            while not stage_done(progress.stage_played, stage, greedy, config.success_threshold):
                if progress.stage_episodes >= next_check:
                    played = progress.stage_played
                    greedy = self._greedy_success(stage, replay, logger, best[0] if best else None)
                    bar.update(progress.stage_played - played)
                    if best is None or greedy > best[0]:
                        best = (greedy, copy.deepcopy(self._policy_network().state_dict()))
                    next_check = progress.stage_episodes + config.greedy_check_every
                    for episode in episodes:
                        window.abandon(episode.start_index)
                    n_step, episodes = self._fresh_episodes(stage, started)
                    started += n_envs
                    continue
                epsilon = epsilon_at(progress.stage_episodes, stage, config, progress.stage_position == 0)
                self.learner.set_learning_rate(learning_rate_at(best[0] if best else None, config))
                self._choose_policy_network(best[0] if best else None)
                results = self._step_all(episodes, list(range(n_envs)), epsilon, n_step, replay)
                update_credit += n_envs * config.updates_per_step
                while len(replay) >= config.learning_starts and update_credit >= 1.0:
                    losses.append(self._update(replay, stage))
                    update_credit -= 1.0
                sps = (progress.env_steps - steps_at_start) / max(1e-9, time.perf_counter() - stage_start)
                for env, result in results.items():
                    if result is None:
                        continue
                    if progress.stage_played < stage.episode_budget:
                        row = self._finish_episode(stage, episodes[env], result.success, epsilon, losses, sps,
                                                   window)
                        logger.log_episode(row, window.rate)
                        bar.update(1)
                        bar.set_postfix(success=f"{window.rate:.2f}", eps=f"{epsilon:.2f}", sps=f"{sps:.0f}")
                        if progress.episodes % config.checkpoint_every == 0:
                            logger.flush()
                            self._save("latest.pt", stage.index)
                    episodes[env] = self._start_episode(stage, env, started)
                    started += 1
        finally:
            bar.close()
        if best is not None:  # the checked weights: those that passed, or (out of budget) the best checked ones
            if best[0] != greedy:
                LOG.info("%s: keeping the weights of its best greedy check (%.3f; last %.3f)", stage.name, best[0],
                         greedy)
            greedy = best[0]
            self.learner.load_weights(best[1])
        seconds = time.perf_counter() - stage_start
        if self._retry(stage, greedy, seconds):
            return
        greedy = self._best_attempt(stage, greedy)
        self._end_stage(stage, window, greedy, seconds, logger, replay)

    def _retry(self, stage: Stage, greedy: float | None, seconds: float) -> bool:
        """With ``stage_retries`` left, a later stage that missed ``success_threshold`` starts again
        from the previous stage's checkpoint (weights, target and optimizer; a new stretch of the
        run's random streams), after saving this attempt's kept weights as
        ``stage<k>_attempt<a>.pt``. Returns True if it did."""
        progress, config = self.progress, self.config
        retries_left = progress.stage_position > 0 and len(progress.earlier_attempts) < config.stage_retries
        if passes(greedy, config.success_threshold) or not retries_left:
            return False
        attempt = progress.attempt
        saved = self._save(f"{stage.name}_attempt{attempt}.pt", stage.index)
        progress.earlier_attempts.append({"greedy_success": greedy, "checkpoint": saved.name,
                                          "episodes": progress.stage_played, "train_episodes": progress.stage_episodes,
                                          "check_episodes": progress.stage_check_episodes,
                                          "seconds": round(seconds, 1)})
        previous_stage = self.stages[progress.stage_position - 1].name
        LOG.info("%s: attempt %d missed %.2f (best check %s); retrying from %s.pt", stage.name, attempt,
                 config.success_threshold, greedy, previous_stage)
        previous = load_checkpoint(self.checkpoint_dir / f"{previous_stage}.pt", map_location=self.device)
        self.learner = self._new_learner(previous.n_actions)
        self.learner.load_state_dict(previous.training_state["learner"])
        progress.restart_stage()
        self._save("latest.pt", stage.index)
        return True

    def _best_attempt(self, stage: Stage, greedy: float | None) -> float | None:
        """The stage's kept greedy success: this attempt's, or (loading its weights) an earlier
        attempt's that checked better."""
        best = max(self.progress.earlier_attempts, key=lambda a: a["greedy_success"] or 0.0, default=None)
        if best is None or (best["greedy_success"] or 0.0) <= (greedy or 0.0):
            return greedy
        LOG.info("%s: keeping attempt %s's weights (%.3f against %.3f)", stage.name, best["checkpoint"],
                 best["greedy_success"], greedy or 0.0)
        kept = load_checkpoint(self.checkpoint_dir / best["checkpoint"], map_location=self.device)
        self.learner.load_weights(kept.model_state)
        return best["greedy_success"]

    def _fresh_episodes(self, stage: Stage, first_index: int,
                        training: bool = True) -> tuple[NStepAccumulator, list[_Episode]]:
        """New (``training`` or check) episodes (start indices from ``first_index``) in every
        environment, dropping those in flight, and an empty n-step window."""
        n_envs = self.backend.n_envs
        n_step = NStepAccumulator(n_envs, self.config.n_step, self.config.gamma)
        return n_step, [self._start_episode(stage, env, first_index + env, training) for env in range(n_envs)]

    def _step_all(self, episodes: list[_Episode], envs: list[int], epsilon: float, n_step: NStepAccumulator,
                  replay: ReplayBuffer | None) -> dict[int, StepResult | None]:
        """One epsilon-greedy step of the policy network in each of ``envs`` (the guide's greedy one
        where it still rolls an episode in); transitions go to ``replay`` (None: nowhere).

        Returns, per environment, the final step's result if its episode ended, else None.
        """
        features = np.stack([episodes[env].features for env in envs])
        tokens = np.stack([episodes[env].tokens for env in envs])
        q = self.learner.q_values(features, tokens, self._policy_network())
        actions = self.learner.epsilon_greedy(q, np.array([self._episode_epsilon(episodes[env], epsilon)
                                                            for env in envs]), self.rng)
        guards = [episodes[env].policy_guard for env in envs]  # check episodes with check_loop_guard
        if any(guard is not None for guard in guards):
            guard_rows(actions, guards, newest_frame(features, self.encoder.feature_dim), q,
                       self.learner.allowed_ids.tolist())
        guided = [row for row, env in enumerate(envs) if episodes[env].guiding]
        if guided:
            actions[guided] = self.guide.act(self.learner, features[guided],
                                             [episodes[envs[row]].plan_index for row in guided],
                                             [episodes[envs[row]].guide_guard for row in guided])
        ended: dict[int, StepResult | None] = {}
        transitions = []
        for row, env in enumerate(envs):
            episode, result = episodes[env], self.backend.step(env, int(actions[row]))
            episode.steps += 1
            episode.total_reward += result.reward
            episode.features = result.features
            episode.guiding = episode.guiding and not self.guide.hands_over(result.info)
            over = result.terminated or episode.steps >= self.config.maxtime
            step = (features[row], tokens[row], int(actions[row]), result.reward, result.features)
            cycle_from = None if over else self._cycle_from(episode, step, result)
            transitions += n_step.push(env, *step, result.terminated, over)
            if cycle_from is not None:
                transitions += self._play_out_cycle(env, episode, cycle_from, n_step)
                over = True
            ended[env] = result if over else None
        if transitions and replay is not None:
            replay.add(*(np.array(column) for column in zip(*transitions)))
        self.progress.env_steps += len(envs)
        return ended

    def _episode_epsilon(self, episode: _Episode, epsilon: float) -> float:
        """The epsilon ``episode`` acts at: the stage's, or at least ``failed_start_epsilon`` where it
        starts where a check failed."""
        return max(epsilon, self.config.failed_start_epsilon) if episode.failed_start else epsilon

    @staticmethod
    def _cycle_from(episode: _Episode, step: tuple, result: StepResult) -> int | None:
        """For a greedy-check episode with ``check_cycle_stop``: record ``step`` and, if it came back
        to a situation it was in before, after how many actions it was there first (else None)."""
        if episode.cycle is None:
            return None
        episode.trail.append(step)
        return episode.cycle.after_step(result.info, result.features, episode.steps)

    def _play_out_cycle(self, env: int, episode: _Episode, start: int, n_step: NStepAccumulator) -> list[tuple]:
        """The transitions the rest of a cycling check episode would give until ``maxtime``: its steps
        since it was first in the situation it came back to, over and over (a frozen greedy policy
        in a deterministic world repeats them exactly). So the replay buffer gets what playing on
        would have given it, without the steps."""
        cycle, rest = episode.trail[start:], self.config.maxtime - episode.steps
        transitions = []
        for k in range(rest):
            transitions += n_step.push(env, *cycle[k % len(cycle)], False, k == rest - 1)
        return transitions

    def _greedy_success(self, stage: Stage, replay: ReplayBuffer, logger: MetricsLogger, best: float | None) -> float:
        """Success of the frozen greedy policy over ``success_window`` episodes from training poses.

        While training, the weights change every few steps, which breaks loops that the frozen
        greedy policy (what ``icl evaluate`` and the policy node run) would stay in; so the stage's
        exit is judged on these episodes. With ``greedy_check_replay`` their transitions go to the
        replay buffer, so that the loops they find are trained away. They count toward the stage's
        budget; a check that the budget's rest cannot fit plays only that rest. With
        ``check_loop_guard`` each check episode acts through its own loop guard (what the policy
        node's ``loop_guard`` and ``icl evaluate --loop-guard`` run), so the exit and the kept
        weights are judged as that policy; without it, ``check_cycle_stop`` fails an episode as
        soon as it would only repeat itself (:class:`CycleWatch`).

        A check that passes plays ``check_confirm_episodes`` more with the same weights and returns
        the success over all its episodes: the first check of a stage to pass is the luckiest of
        its checks, so it alone over-states what the weights do elsewhere.

        With ``check_early_stop`` a check stops as soon as it can neither pass nor beat ``best``
        (the stage's best check so far): its episodes in flight are abandoned (and counted as
        played), and it returns its upper bound, every unplayed episode counted a success (at most
        ``best``, so it changes neither the exit, the kept weights nor the learning rate).
        """
        replay_or_none = replay if self.config.greedy_check_replay else None
        progress, n_envs, config = self.progress, self.backend.n_envs, self.config
        budget_left = stage.episode_budget - progress.stage_played
        size = min(config.success_window, budget_left)
        confirm = min(config.check_confirm_episodes, budget_left - size)
        start_steps, successes, finished, stopped, active = progress.env_steps, 0, 0, False, []
        failed_starts: list[list[Any]] = []
        while not stopped:
            if finished == size:
                if not confirm or not passes(successes / size, config.success_threshold):
                    break
                size, confirm = size + confirm, 0  # it passed: the same weights play on
            n_step, episodes = self._fresh_episodes(stage, 0, training=False)
            active = list(range(min(n_envs, size - finished)))
            while active:
                ended = self._step_all(episodes, active, 0.0, n_step, replay_or_none)
                outcomes = [result.success for result in ended.values() if result is not None]
                failed_starts += [episodes[env].start for env, result in ended.items()
                                  if result is not None and not result.success]
                finished, successes = finished + len(outcomes), successes + sum(outcomes)
                active = [env for env in active if ended[env] is None]
                stopped = finished < size and self._check_is_moot(successes + size - finished, size, best)
                if stopped:
                    break
        rate = (successes + size - finished) / size
        played = finished + (len(active) if stopped else 0)
        progress.stage_check_episodes += played
        progress.check_episodes += played
        progress.failed_starts = failed_starts
        logger.log_check({"stage": stage.index + 1, "attempt": progress.attempt,
                          "stage_episode": progress.stage_episodes,
                          "episodes": played, "greedy_success": rate, "env_steps": progress.env_steps - start_steps,
                          "check_episodes": progress.check_episodes, "wall_time": self._wall_time(),
                          "complete": int(not stopped)}, progress.episodes)
        LOG.info("%s after %d episodes: greedy success %s%.3f over %d episodes", stage.name, progress.stage_episodes,
                 "at most " if stopped else "", rate, size)
        return rate

    def _check_is_moot(self, most_successes: int, size: int, best: float | None) -> bool:
        """True if a check that can reach at most ``most_successes`` of ``size`` can neither pass the
        stage nor beat its ``best`` check (only with ``check_early_stop``)."""
        if not self.config.check_early_stop or best is None:
            return False
        most = most_successes / size
        return most <= best and not passes(most, self.config.success_threshold)

    def _choose_policy_network(self, best_check: float | None) -> None:
        """Make the target network the stage's policy where :func:`acts_with_target` says so. Where it
        takes over within a stage (``target_after_drop``) it becomes a snapshot: synced to the online
        weights, which that check has just judged, and from then on every ``target_sync_updates``
        updates instead of Polyak-averaged, for the rest of the stage."""
        target = acts_with_target(best_check, self.config)
        if self.config.policy_network == "target_after_drop":
            if target and not self.policy_is_target:
                self.learner.sync_target()
            self.learner.target_tau = 0.0 if target else self.config.target_tau
        self.policy_is_target = target

    def _policy_network(self) -> torch.nn.Module:
        """The weights that act (training episodes, epsilon-greedy, and greedy checks) and that a stage
        keeps: the online network, or the target network (a snapshot of the online weights between
        hard syncs, or Polyak-averaged with ``target_tau``; ``policy_network``)."""
        return self.learner.target if self.policy_is_target else self.learner.online

    def _update(self, replay: ReplayBuffer, stage: Stage) -> float:
        """One update on ``batch_size`` rows: TD transitions of the stage, and (``rehearsal_fraction``
        of the rows, once an earlier stage is kept) kept rows whose Q-values are distilled."""
        size = self.config.batch_size
        rehearsed = round(self.config.rehearsal_fraction * size) if len(self.rehearsal) else 0
        try:
            loss = self.learner.update(replay.sample(size - rehearsed),
                                       self.rehearsal.sample(rehearsed) if rehearsed else None)
        except NonFiniteLossError as error:
            latest = self.checkpoint_dir / "latest.pt"
            kept = f"last good checkpoint: {latest}" if latest.exists() else "no checkpoint was saved yet"
            raise TrainingError(f"{stage.name} stopped: {error}; {kept}") from None
        self.progress.updates = self.learner.updates
        return loss

    def _finish_episode(self, stage: Stage, episode: _Episode, success: bool, epsilon: float,
                        losses: deque[float], sps: float, window: SuccessWindow) -> dict[str, Any]:
        progress = self.progress
        window.add(episode.start_index, success)
        progress.success_history = list(window.outcomes)
        progress.stage_episodes += 1
        progress.episodes += 1
        row = {"episode": progress.episodes, "stage": stage.index + 1, "stage_episode": progress.stage_episodes,
               "object": stage.objects[episode.plan_index], "layout": episode.layout,
               "attempt": progress.attempt, "guided": int(episode.guided),
               "failed_start": int(episode.failed_start),
               "return": episode.total_reward,
               "length": episode.steps, "success": int(success), "epsilon": self._episode_epsilon(episode, epsilon),
               "td_loss": float(np.mean(losses)) if losses else "", "env_steps": progress.env_steps,
               "sps": sps, "wall_time": self._wall_time(), "check_episodes": progress.check_episodes}
        if self.progress_callback is not None:
            self.progress_callback({"stage": stage.index + 1, "n_stages": self.plan.n_stages,
                                    "stage_text": stage.plans[0].text, "episode": progress.stage_episodes,
                                    "episode_budget": stage.episode_budget, "success_rate": window.rate,
                                    "epsilon": epsilon, "sps": sps, "env_steps": progress.env_steps,
                                    "check_episodes": progress.stage_check_episodes})
        return row

    def _end_stage(self, stage: Stage, window: SuccessWindow, greedy: float | None, seconds: float,
                   logger: MetricsLogger, replay: ReplayBuffer) -> None:
        progress = self.progress
        if self.config.rehearsal_fraction > 0 and len(replay):
            self.rehearsal.keep(stage.index, replay, self.config.rehearsal_capacity, self._checked_q_values)
            self.rehearsal.save(self.rehearsal_path)
        earlier = progress.earlier_attempts
        result = {"stage": stage.index + 1, "text": stage.plans[0].text,
                  "episodes": progress.stage_played + sum(a["episodes"] for a in earlier),
                  "train_episodes": progress.stage_episodes + sum(a["train_episodes"] for a in earlier),
                  "check_episodes": progress.stage_check_episodes + sum(a["check_episodes"] for a in earlier),
                  "attempts": len(earlier) + 1, "earlier_attempts": list(earlier),
                  "train_success_rate": window.rate, "greedy_success_rate": greedy, "env_steps": progress.env_steps,
                  "seconds": round(seconds + sum(a.get("seconds", 0.0) for a in earlier), 1),
                  "n_actions": stage.n_actions}
        LOG.info("finished %s: %s", stage.name, json.dumps(result))
        progress.stage_results.append(result)
        progress.stage_position += 1
        progress.restart_stage()
        progress.earlier_attempts = []
        logger.flush()
        rows = [row for row in read_metrics(logger.csv_path) if row["stage"] == stage.index + 1]
        plot_stage_curve(rows, f"{stage.name}: {stage.plans[0].text}", self.run_dir / "curves" / f"{stage.name}.png",
                         self.config.success_window)
        self._save(f"{stage.name}.pt", stage.index)
        self._save("latest.pt", stage.index)
        if progress.stage_position == len(self.stages):
            self._save("model.pt", stage.index)

    def _checked_q_values(self, features: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        """Q-values of the stage's kept weights, NaN where the stage masks an action."""
        q = np.concatenate([self.learner.q_values(features[i:i + 4096], tokens[i:i + 4096])
                            for i in range(0, len(tokens), 4096)])
        q[:, ~self.learner.allowed.cpu().numpy()] = np.nan
        return q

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

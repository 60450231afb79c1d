"""The greedy check of a stage, in the manner of Stable-Baselines3's ``EvalCallback``.

Every ``checks.every`` training episodes (once the stage's minimum is played) the acting weights
play ``checks.success_window`` episodes greedily, frozen, from training poses (:meth:`GreedyCheck.run`).
While training, the weights change every few steps, which breaks loops that the frozen greedy
policy (what ``icl evaluate`` and the policy node run) would stay in; so a stage's exit is judged
on these episodes. Their transitions go to the replay buffer, so that the loops they find are
trained away, and they count toward the stage's budget. With ``checks.loop_guard`` each check
episode acts through its own loop guard, so the exit and the kept weights are judged as that
policy; without it, ``checks.cycle_stop`` fails an episode as soon as it would only repeat itself.

A check that passes plays ``checks.confirm_episodes`` more with the same weights and counts all of
them: the first check of a stage to pass is the luckiest of its checks, so it alone over-states
what the weights do elsewhere.

The check owns what its results decide (:meth:`GreedyCheck.after`): the best check's weights,
which the stage keeps; the learning-rate drop (``checks.learning_rate_drop_at``); which network
acts (``dqn.policy_network``: from ``checks.target_acts_at`` on, the target, a snapshot synced to
the checked weights there and every ``dqn.target_sync_updates`` after); and whether a stage that
missed ``checks.success_threshold`` is retried (``curriculum.stage_retries``).
"""
from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any, Callable

import torch

from icl_policy_node.core.checkpoint import load_checkpoint
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training.curriculum import Stage, passes
from icl_policy_node.training.dqn import DQNLearner, NetworkActor
from icl_policy_node.training.replay_buffer import ReplayBuffer
from icl_policy_node.training.rollout import Episode, Rollout

LOG = logging.getLogger("icl.train")

#: Starts the check episode of one environment: ``start(env)``.
EpisodeStart = Callable[[int], Episode]


class GreedyCheck:
    """The checks of one attempt at one stage, and what they decide (see the module docstring)."""

    def __init__(self, config: TrainConfig, stage: Stage, learner: DQNLearner, first_at: int) -> None:
        self.config, self.stage, self.learner = config, stage, learner
        self.next_at = first_at  # the stage's training episodes at the next check
        self.last: float | None = None  # the latest check's success
        self.best: tuple[float, dict[str, torch.Tensor]] | None = None  # the best check: (success, weights)
        self.target_acts = False
        self.after(None)

    def due(self, stage_episodes: int) -> bool:
        """Whether the stage has played enough training episodes for the next check."""
        return stage_episodes >= self.next_at

    def stage_done(self, played: int) -> bool:
        """True once the stage's budget is spent, or (after its minimum) the latest check passed."""
        if played >= self.stage.episode_budget:
            return True
        return played >= self.stage.min_episodes and passes(self.last, self.config.checks.success_threshold)

    def actor(self) -> NetworkActor:
        """The weights that act (training episodes and checks) and that the stage keeps."""
        return NetworkActor(self.learner, self.learner.target if self.target_acts else self.learner.online)

    def run(self, rollout: Rollout, start: EpisodeStart, budget_left: int,
            replay: ReplayBuffer) -> tuple[float, int, int, list[list[Any]]]:
        """Play the check (at most ``budget_left`` episodes); returns its success, its episodes, its
        env steps and the starts of its failed episodes."""
        checks, n_envs = self.config.checks, rollout.backend.n_envs
        size = min(checks.success_window, budget_left)
        confirm = min(checks.confirm_episodes, budget_left - size)
        successes, finished, steps, failed_starts = 0, 0, 0, []
        while True:
            if finished == size:
                if not confirm or not passes(successes / size, checks.success_threshold):
                    break
                size, confirm = size + confirm, 0  # it passed: the same weights play on
            rollout.restart()
            episodes = [start(env) for env in range(n_envs)]
            active = list(range(min(n_envs, size - finished)))
            actor = self.actor()
            while active:
                ended = rollout.step(episodes, active, actor, 0.0, replay)
                steps += len(active)
                outcomes = [result.success for result in ended.values() if result is not None]
                failed_starts += [episodes[env].start for env, result in ended.items()
                                  if result is not None and not result.success]
                finished, successes = finished + len(outcomes), successes + sum(outcomes)
                active = [env for env in active if ended[env] is None]
        return successes / size, size, steps, failed_starts

    def after(self, success: float | None, stage_episodes: int = 0) -> None:
        """Take in the ``success`` of a check after ``stage_episodes`` training episodes (None: the
        stage starts): keep the weights of the best check, plan the next check, then set the
        learning rate and the acting network by the best check so far."""
        if success is not None:
            self.last = success
            if self.best is None or success > self.best[0]:
                self.best = (success, copy.deepcopy(self.actor().network.state_dict()))
            self.next_at = stage_episodes + self.config.checks.every
        best = self.best[0] if self.best else None
        checks, optimisation = self.config.checks, self.config.optimisation
        dropped = passes(best, checks.learning_rate_drop_at)
        self.learner.set_learning_rate(optimisation.learning_rate * (optimisation.learning_rate_drop if dropped
                                                                     else 1.0))
        if self.config.dqn.policy_network == "target_after_check":
            target = passes(best, checks.target_acts_at)
            if target and not self.target_acts:
                self.learner.sync_target()
            self.learner.target_tau = 0.0 if target else self.config.dqn.target_tau
            self.target_acts = target

    def kept(self) -> float | None:
        """The stage's checked success, with the learner holding the weights it keeps: those of the
        check that passed or, out of budget, of the best check (None: no check was played)."""
        if self.best is None:
            return self.last
        if self.best[0] != self.last:
            LOG.info("%s: keeping the weights of its best greedy check (%.3f; last %.3f)", self.stage.name,
                     self.best[0], self.last)
        self.learner.load_weights(self.best[1])
        return self.best[0]

    def retry_wanted(self, success: float | None, position: int, retries: int) -> bool:
        """Whether the stage at ``position`` of the run's stages, which kept ``success`` and was
        retried ``retries`` times, starts again from the previous stage's weights (a later stage
        that missed the threshold, with retries left)."""
        return (position > 0 and retries < self.config.curriculum.stage_retries
                and not passes(success, self.config.checks.success_threshold))

    def best_attempt(self, success: float | None, earlier: list[dict[str, Any]], checkpoint_dir: Path) -> float | None:
        """The stage's kept success after its last attempt (``success``): that attempt's, or an
        ``earlier`` one's that checked better, whose weights (in ``checkpoint_dir``) the learner loads."""
        best = max(earlier, key=lambda a: a["greedy_success"] or 0.0, default=None)
        if best is None or (best["greedy_success"] or 0.0) <= (success or 0.0):
            return success
        LOG.info("%s: keeping attempt %s's weights (%.3f against %.3f)", self.stage.name, best["checkpoint"],
                 best["greedy_success"], success or 0.0)
        kept = load_checkpoint(checkpoint_dir / best["checkpoint"], map_location=self.learner.device)
        self.learner.load_weights(kept.model_state)
        return best["greedy_success"]

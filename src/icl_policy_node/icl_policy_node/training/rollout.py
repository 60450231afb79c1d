"""The one rollout: episodes in a backend's environments, stepped together.

Training, the trainer's greedy checks and ``icl evaluate`` all play their episodes here. Each step
takes one batch of Q-values from an :class:`Actor` for every environment still playing, acts
epsilon-greedily over the actions it allows (greedy at epsilon 0, drawing nothing), through the
episode's loop guard where it has one, and through the previous stage's guide where it still
rolls an episode in; it steps the backend, keeps the episode's counts, and gives its
transitions, as n-step ones, to a replay buffer (none: nowhere). An episode ends when it
terminates, reaches the step limit, or (with a :class:`CycleWatch`) comes back to a situation it
was in: a frozen greedy policy in a deterministic world then repeats itself until the limit, so
the rest is played out as transitions without stepping the world.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from icl_policy_node.core.feature_history import newest_frame
from icl_policy_node.core.greedy import epsilon_greedy
from icl_policy_node.core.loop_guard import CycleWatch, LoopGuard, guard_rows
from icl_policy_node.training.backend import EnvBackend, StepResult
from icl_policy_node.training.guide import StageGuide
from icl_policy_node.training.replay_buffer import NStepAccumulator, ReplayBuffer


class Actor(Protocol):
    """What acts in a rollout: Q-values for a batch of states and instructions, and the actions allowed."""

    allowed: np.ndarray  # bool over the network's actions

    def q_values(self, features: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        """N x n_actions Q-values (float32) of N (features, tokens) rows."""
        ...


@dataclass
class Episode:
    """One episode in one environment: where it started, what it reads, and how it has gone."""

    start_index: int  # episodes started before it in this stage (and session)
    layout: str
    start: list[Any]  # what reset it: (index of the stage's plan, layout or None, start seed)
    tokens: np.ndarray
    features: np.ndarray
    shortest: int = 0  # the oracle's action count from its start
    epsilon_floor: float = 0.0  # its least epsilon (an episode that starts where a check failed)
    guided: bool = False  # the previous stage rolled it in (``exploration.guide_fraction``)
    guiding: bool = False  # the guide still acts
    guide_guard: LoopGuard | None = None  # the guide's loop guard (``exploration.guide_loop_guard``)
    policy_guard: LoopGuard | None = None  # the acting policy's (a check's with ``checks.loop_guard``)
    cycle: CycleWatch | None = None  # with a cycle stop
    trail: list[tuple] = field(default_factory=list)  # its steps: (features, tokens, action, reward, next features)
    steps: int = 0
    total_reward: float = 0.0
    cycled: bool = False  # it ended by coming back to a situation it was in

    @property
    def plan_index(self) -> int:
        """Which of the stage's plans it plays."""
        return self.start[0]

    @property
    def failed_start(self) -> bool:
        """It starts where a check episode failed (it explores at its floor at least)."""
        return self.epsilon_floor > 0.0

    def epsilon(self, epsilon: float) -> float:
        """The epsilon it acts at when the stage's is ``epsilon``."""
        return max(epsilon, self.epsilon_floor)

    def watch_cycles(self, info: dict[str, Any]) -> None:
        """End it as soon as it comes back to a situation it was in (from ``info``, its reset's)."""
        self.cycle = CycleWatch()
        self.cycle.after_step(info, self.features, 0)


class Rollout:
    """Steps :class:`Episode` s of ``backend``'s environments together (see the module docstring)."""

    def __init__(self, backend: EnvBackend, maxtime: int, n_step: int, gamma: float, view_dim: int,
                 rng: np.random.Generator) -> None:
        self.backend, self.maxtime, self.view_dim, self.rng = backend, maxtime, view_dim, rng
        self._n, self._gamma = n_step, gamma
        self.n_step = NStepAccumulator(backend.n_envs, n_step, gamma)

    def restart(self) -> None:
        """Forget the n-step windows: the episodes in flight are dropped."""
        self.n_step = NStepAccumulator(self.backend.n_envs, self._n, self._gamma)

    def step(self, episodes: list[Episode], envs: list[int], actor: Actor, epsilon: float = 0.0,
             replay: ReplayBuffer | None = None, guide: StageGuide | None = None) -> dict[int, StepResult | None]:
        """One step of ``actor`` in each of ``envs`` at ``epsilon`` (each episode's own floor above it);
        returns, per environment, the final step's result where its episode ended, else None."""
        features = np.stack([episodes[env].features for env in envs])
        tokens = np.stack([episodes[env].tokens for env in envs])
        q = actor.q_values(features, tokens)
        actions = epsilon_greedy(q, actor.allowed, np.array([episodes[env].epsilon(epsilon) for env in envs]),
                                 self.rng)
        guards = [episodes[env].policy_guard for env in envs]
        if any(guard is not None for guard in guards):
            guard_rows(actions, guards, newest_frame(features, self.view_dim), q,
                       np.flatnonzero(actor.allowed).tolist())
        guided = [row for row, env in enumerate(envs) if episodes[env].guiding]
        if guided:
            actions[guided] = guide.act(features[guided], [episodes[envs[row]].plan_index for row in guided],
                                        [episodes[envs[row]].guide_guard for row in guided])
        ended: dict[int, StepResult | None] = {}
        transitions = []
        for row, env in enumerate(envs):
            episode, result = episodes[env], self.backend.step(env, int(actions[row]))
            episode.steps += 1
            episode.total_reward += result.reward
            episode.features = result.features
            episode.guiding = episode.guiding and not guide.hands_over(result.info)
            over = result.terminated or episode.steps >= self.maxtime
            step = (features[row], tokens[row], int(actions[row]), result.reward, result.features)
            cycle_from = None if over else self._cycle_from(episode, step, result)
            transitions += self.n_step.push(env, *step, result.terminated, over)
            if cycle_from is not None:
                transitions += self._play_out_cycle(env, episode, cycle_from)
                episode.cycled = over = True
            ended[env] = result if over else None
        if transitions and replay is not None:
            replay.add(*(np.array(column) for column in zip(*transitions)))
        return ended

    @staticmethod
    def _cycle_from(episode: Episode, step: tuple, result: StepResult) -> int | None:
        """With a cycle watch: record ``step`` and, if the episode came back to a situation it was in
        before, after how many actions it was there first (else None)."""
        if episode.cycle is None:
            return None
        episode.trail.append(step)
        return episode.cycle.after_step(result.info, result.features, episode.steps)

    def _play_out_cycle(self, env: int, episode: Episode, start: int) -> list[tuple]:
        """The transitions the rest of a cycling episode would give until the step limit: its steps
        since it was first in the situation it came back to, over and over (a frozen greedy policy
        in a deterministic world repeats them exactly)."""
        cycle, rest = episode.trail[start:], self.maxtime - episode.steps
        transitions = []
        for k in range(rest):
            transitions += self.n_step.push(env, *cycle[k % len(cycle)], False, k == rest - 1)
        return transitions

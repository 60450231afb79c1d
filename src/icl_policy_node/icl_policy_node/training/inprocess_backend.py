"""The in-process environment backend: ``n_envs`` episodes in one ``icl_sim_node`` world.

Each environment is a :class:`~icl_sim_node.core.episode.TaskEpisode` (the one episode core the
gym env and the sim node wrap too), all sharing one :class:`KitchenWorld` (one PyBullet client,
one render and visibility cache) and one start sampler. Observations are frozen features from a
:class:`FeatureCache`, so the encoder runs once per distinct state. Start poses follow the
episode core's start rule in one part of the layout's seeded split: training uses "train",
evaluation the held-out rest.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from icl_instruction_node.core.plan import Plan
from icl_sim_node.core.episode import StartSampler, TaskEpisode, check_start_set
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.world import KitchenWorld, WorldConfig, WorldState

from icl_policy_node.core.encoders import FrozenEncoder
from icl_policy_node.core.features import FeatureCache
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training.trainer import StepResult


class InProcessBackend:
    """:class:`icl_policy_node.training.trainer.EnvBackend` on a local world (see the module docstring)."""

    def __init__(self, world: KitchenWorld, encoder: FrozenEncoder, reward: RewardConfig, n_envs: int,
                 sampler: StartSampler, start_set: str = "train") -> None:
        if n_envs < 1:
            raise ValueError(f"need n_envs >= 1, got {n_envs}")
        self.world = world
        self.cache = FeatureCache(encoder)
        self.n_envs = n_envs
        self.feature_dim = encoder.feature_dim
        self.start_set = check_start_set(start_set)
        self.episodes = [TaskEpisode(world, reward, sampler) for _ in range(n_envs)]

    @classmethod
    def from_config(cls, config: TrainConfig, encoder: FrozenEncoder, start_set: str = "train",
                    n_envs: int | None = None) -> "InProcessBackend":
        """A backend on ``config.layout`` whose episodes start in the split part ``start_set``."""
        check_start_set(start_set)
        world = KitchenWorld(WorldConfig(layout=config.layout, image_size=config.image_size, seed=config.seed,
                                         render_cache_size=0))
        sampler = StartSampler(world, config.holdout_fraction)
        return cls(world, encoder, config.reward, n_envs or config.n_envs, sampler, start_set)

    def features(self, state: WorldState) -> np.ndarray:
        """Frozen features of ``state`` (rendered and encoded on the first visit only)."""
        return self.cache.features(self.world.state_key(state), lambda: self.world.render_state(state))

    def reset(self, env: int, plan: Plan, seed: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Start ``plan`` in environment ``env`` from a start pose drawn with ``seed``."""
        state = self.episodes[env].reset(plan, np.random.default_rng(seed), self.start_set)
        return self.features(state), {"start_pose": state.pose.to_dict(), "state_key": self.world.state_key(state),
                                      "shortest_path_length": self.episodes[env].shortest}

    def step(self, env: int, action: int) -> StepResult:
        """Apply ``action`` to environment ``env``'s episode."""
        episode = self.episodes[env]
        if episode.plan is None:
            raise RuntimeError(f"environment {env} was stepped before reset")
        step = episode.step(action)
        if step.event is None:
            raise RuntimeError(f"environment {env} was stepped after its episode ended; reset it first")
        return StepResult(self.features(episode.state), step.reward, step.terminated, step.event.success,
                          {"event": step.outcome.event, "subtask_index": step.event.subtask_index,
                           "reason": step.event.reason})

    def close(self) -> None:
        """Release the world's PyBullet client."""
        self.world.close()

"""The in-process environment backend: ``n_envs`` episodes in local ``icl_sim_node`` worlds.

Each environment is a :class:`~icl_sim_node.core.episode.TaskEpisode` (the one episode core the
gym env and the sim node wrap too). A layout's environments share one :class:`KitchenWorld` (one
PyBullet client, one render and visibility cache), one start sampler and one
:class:`FeatureCache`, so the encoder runs once per distinct state of the layout. The backend
starts with one layout; ``reset(..., layout=NAME)`` builds another layout's world, sampler and
cache on first use (a world config like the first one's, its layout replaced) and moves the
environment there. Start poses follow the episode core's start rule in one part of each layout's
seeded split: training uses "train", evaluation the held-out rest.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from icl_instruction_node.core.plan import Plan
from icl_sim_node.core.episode import StartSampler, TaskEpisode, check_start_set
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.world import KitchenWorld, Pose, WorldConfig, WorldState

from icl_policy_node.core.encoders import FrozenEncoder
from icl_policy_node.core.features import FeatureCache
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training.backend import StepResult


@dataclasses.dataclass
class LayoutWorld:
    """One layout's world, feature cache and one episode per environment."""

    world: KitchenWorld
    cache: FeatureCache
    episodes: list[TaskEpisode]

    def observe(self, state: WorldState) -> tuple[np.ndarray, tuple]:
        """Frozen features of ``state`` (rendered and encoded on the first visit only) and its state key."""
        key = self.world.state_key(state)
        return self.cache.features(key, lambda: self.world.render_state(state)), key


class InProcessBackend:
    """:class:`icl_policy_node.training.trainer.EnvBackend` on local worlds (see the module docstring)."""

    def __init__(self, world: KitchenWorld, encoder: FrozenEncoder, reward: RewardConfig, n_envs: int,
                 sampler: StartSampler, start_set: str = "train") -> None:
        if n_envs < 1:
            raise ValueError(f"need n_envs >= 1, got {n_envs}")
        self.encoder = encoder
        self.reward = reward
        self.n_envs = n_envs
        self.feature_dim = encoder.feature_dim
        self.start_set = check_start_set(start_set)
        self.holdout_fraction = sampler.holdout_fraction
        self.layout = world.layout.name
        self.layouts: dict[str, LayoutWorld] = {self.layout: self._layout_world(world, sampler)}
        self._current = [self.layouts[self.layout]] * n_envs  # the layout each environment is in

    @classmethod
    def from_config(cls, config: TrainConfig, encoder: FrozenEncoder, start_set: str = "train",
                    n_envs: int | None = None) -> "InProcessBackend":
        """A backend on ``config.task.layout`` (others on first use) whose episodes start in ``start_set``."""
        check_start_set(start_set)
        world = KitchenWorld(WorldConfig(layout=config.task.layout, image_size=config.task.image_size, seed=config.seed,
                                         render_cache_size=0))
        sampler = StartSampler(world, config.task.holdout_fraction)
        return cls(world, encoder, config.reward, n_envs or config.run.n_envs, sampler, start_set)

    def _layout_world(self, world: KitchenWorld, sampler: StartSampler) -> LayoutWorld:
        return LayoutWorld(world, FeatureCache(self.encoder),
                           [TaskEpisode(world, self.reward, sampler) for _ in range(self.n_envs)])

    def _layout_named(self, name: str) -> LayoutWorld:
        """The layout ``name``'s world, cache and episodes, built on first use."""
        if name not in self.layouts:
            first = self.layouts[self.layout].world
            world = KitchenWorld(dataclasses.replace(first.config, layout=name))
            self.layouts[name] = self._layout_world(world, StartSampler(world, self.holdout_fraction))
        return self.layouts[name]

    @property
    def episodes(self) -> list[TaskEpisode]:
        """Each environment's episode (in the layout it was last reset in)."""
        return [place.episodes[env] for env, place in enumerate(self._current)]

    def cache_states(self) -> dict[str, int]:
        """Cached feature rows per layout (each ``feature_dim`` float32s)."""
        return {name: len(place.cache) for name, place in self.layouts.items()}

    def start_poses(self, plan: Plan, layout: str | None = None) -> list[Pose]:
        """Every pose of the backend's start set that an episode of ``plan`` may start from in
        ``layout`` (default: the backend's first layout), in a fixed order."""
        return self._layout_named(layout or self.layout).episodes[0].sampler.starts(plan, self.start_set)

    def reset(self, env: int, plan: Plan, seed: int, layout: str | None = None,
              start: Pose | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start ``plan`` in environment ``env`` from ``start`` or else a start pose drawn with
        ``seed``, in ``layout`` (default: the backend's first layout)."""
        place = self._layout_named(layout or self.layout)
        self._current[env] = place
        episode = place.episodes[env]
        state = episode.reset(plan, np.random.default_rng(seed), self.start_set, start)
        features, key = place.observe(state)
        return features, {"start_pose": state.pose.to_dict(), "state_key": key,
                          "shortest_path_length": episode.shortest, "layout": place.world.layout.name}

    def step(self, env: int, action: int) -> StepResult:
        """Apply ``action`` to environment ``env``'s episode."""
        place = self._current[env]
        episode = place.episodes[env]
        if episode.plan is None:
            raise RuntimeError(f"environment {env} was stepped before reset")
        step = episode.step(action)
        if step.event is None:
            raise RuntimeError(f"environment {env} was stepped after its episode ended; reset it first")
        features, key = place.observe(episode.state)
        return StepResult(features, step.reward, step.terminated, step.event.success,
                          {"event": step.outcome.event, "subtask_index": step.event.subtask_index,
                           "reason": step.event.reason, "state_key": key})

    def close(self) -> None:
        """Release every layout's PyBullet client."""
        for place in self.layouts.values():
            place.world.close()

"""The in-process environment backend: ``n_envs`` episodes in one ``icl_sim_node`` world.

The world's transitions are pure functions of a discrete state, so one :class:`KitchenWorld`
(one PyBullet client, one render and visibility cache) serves every environment: each keeps its
own state and task verifier. Observations are frozen features from a :class:`FeatureCache`, so
the encoder runs once per distinct state. Start poses come from a fixed split of the layout's
free poses: training uses one part, evaluation can use the held-out rest.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from icl_instruction_node.plan import Plan
from icl_sim_node.tasks import RewardConfig, TaskVerifier
from icl_sim_node.world import KitchenWorld, Pose, WorldConfig, WorldState

from icl_policy_node.config import TrainConfig
from icl_policy_node.encoders import FrozenEncoder
from icl_policy_node.features import FeatureCache
from icl_policy_node.trainer import StepResult

#: The split of start poses never depends on the training seed, so held-out poses stay held out.
POSE_SPLIT_SEED = 12345
POSE_SETS: tuple[str, ...] = ("train", "heldout", "all")


def split_start_poses(world: KitchenWorld, holdout_fraction: float) -> dict[str, list[Pose]]:
    """``{"train", "heldout", "all"}`` start poses; a fixed random ``holdout_fraction`` of the free poses is
    held out."""
    poses = world.free_poses()
    order = np.random.default_rng(POSE_SPLIT_SEED).permutation(len(poses))
    n_heldout = int(round(holdout_fraction * len(poses)))
    heldout = sorted(poses[i] for i in order[:n_heldout])
    train = sorted(poses[i] for i in order[n_heldout:])
    return {"train": train, "heldout": heldout, "all": sorted(poses)}


def reward_config(config: TrainConfig) -> RewardConfig:
    """The task reward of a training config."""
    return RewardConfig(config.step_penalty, tuple(config.stage_rewards), config.reward_scaling, config.reward_shaping)


class InProcessBackend:
    """:class:`icl_policy_node.trainer.EnvBackend` on a local world (see the module docstring)."""

    def __init__(self, world: KitchenWorld, encoder: FrozenEncoder, reward: RewardConfig, n_envs: int,
                 start_poses: list[Pose]) -> None:
        if n_envs < 1 or not start_poses:
            raise ValueError(f"need n_envs >= 1 and some start poses, got {n_envs} and {len(start_poses)} poses")
        self.world = world
        self.cache = FeatureCache(encoder)
        self.reward = reward
        self.n_envs = n_envs
        self.feature_dim = encoder.feature_dim
        self.start_poses = start_poses
        self.states: list[WorldState | None] = [None] * n_envs
        self.verifiers: list[TaskVerifier | None] = [None] * n_envs

    @classmethod
    def from_config(cls, config: TrainConfig, encoder: FrozenEncoder, poses: str = "train",
                    n_envs: int | None = None) -> "InProcessBackend":
        """A backend on ``config.layout`` whose episodes start from the pose set ``poses``."""
        if poses not in POSE_SETS:
            raise ValueError(f"unknown pose set {poses!r}; supported: {', '.join(POSE_SETS)}")
        world = KitchenWorld(WorldConfig(layout=config.layout, image_size=config.image_size, seed=config.seed,
                                         render_cache_size=0))
        split = split_start_poses(world, config.holdout_fraction)
        return cls(world, encoder, reward_config(config), n_envs or config.n_envs, split[poses])

    def features(self, state: WorldState) -> np.ndarray:
        """Frozen features of ``state`` (rendered and encoded on the first visit only)."""
        return self.cache.features(self.world.state_key(state), lambda: self.world.render_state(state))

    def reset(self, env: int, plan: Plan, seed: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Start ``plan`` in environment ``env`` from a start pose drawn with ``seed``."""
        pose = self.start_poses[int(np.random.default_rng(seed).integers(len(self.start_poses)))]
        state = self.world.reset(start_pose=pose)
        verifier = TaskVerifier(plan, self.reward)
        verifier.reset(self.world)
        self.states[env], self.verifiers[env] = state, verifier
        return self.features(state), {"start_pose": pose.to_dict(), "state_key": self.world.state_key(state)}

    def step(self, env: int, action: int) -> StepResult:
        """Apply ``action`` to environment ``env``'s state and judge it with its verifier."""
        state, verifier = self.states[env], self.verifiers[env]
        if state is None or verifier is None:
            raise RuntimeError(f"environment {env} was stepped before reset")
        self.world.set_state(state)
        outcome = self.world.step(action)
        event = verifier.update(self.world, outcome)
        self.states[env] = self.world.state
        return StepResult(self.features(self.world.state), event.reward, event.done, event.success,
                          {"event": outcome.event, "subtask_index": event.subtask_index, "reason": event.reason})

    def close(self) -> None:
        """Release the world's PyBullet client."""
        self.world.close()

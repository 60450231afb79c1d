"""ICLKitchen-v0 as other gymnasium code uses it: registration, time limit, render mode, 0-d array
actions, the fixed action space with masks (a masked action is a no-op), gymnasium's checker and a
Stable-Baselines3 loop."""
from __future__ import annotations

import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from icl_sim_node import ENV_ID, MAX_EPISODE_STEPS
from icl_sim_node.core.env import ICLKitchenEnv
from icl_sim_node.core.world import N_AGENT_ACTIONS

SMALL = {"layout": "tiny", "image_size": 32}


def test_make_with_the_module_prefix_registers_the_env_in_a_fresh_interpreter() -> None:
    code = ("import gymnasium; env = gymnasium.make('icl_sim_node:ICLKitchen-v0', layout='tiny', image_size=32); "
            "print(env.spec.id, env.spec.max_episode_steps, type(env.unwrapped).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True).stdout
    assert out.split() == [ENV_ID, str(MAX_EPISODE_STEPS), "ICLKitchenEnv"]


def test_registered_time_limit_is_the_envs_step_limit() -> None:
    env = gymnasium.make(ENV_ID, **SMALL, stage=1)
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS == env.unwrapped.max_steps
    env.reset(seed=0)
    truncated, steps = False, 0
    while not truncated:
        _, _, terminated, truncated, _ = env.step(1)  # turning in place never finds anything
        assert not terminated
        steps += 1
    assert steps == MAX_EPISODE_STEPS
    env.close()


def test_render_mode_defaults_to_none_and_rgb_array_renders_the_observed_frame() -> None:
    plain = gymnasium.make(ENV_ID, **SMALL)
    assert plain.unwrapped.render_mode is None
    rendering = gymnasium.make(ENV_ID, **SMALL, render_mode="rgb_array")
    observation, _ = rendering.reset(seed=4)
    assert np.array_equal(rendering.render(), observation["image"])
    with pytest.raises(ValueError, match="render_mode 'human' is not supported"):
        ICLKitchenEnv(**SMALL, render_mode="human")
    plain.close()
    rendering.close()


@pytest.mark.parametrize("action", [np.array(2), np.int64(2), 2, np.array(2, dtype=np.int32)])
def test_every_action_the_space_contains_is_accepted(action: object) -> None:
    env = ICLKitchenEnv(**SMALL, stage=1)
    env.reset(seed=1)
    assert env.action_space.contains(action)
    _, _, _, _, info = env.step(action)  # type: ignore[arg-type]
    assert info["steps"] == 1


@pytest.mark.parametrize("action", [np.array(3), np.array([1]), np.array(1.0), np.array(True), 1.0, True])
def test_actions_outside_the_space_are_refused_naming_the_allowed_ones(action: object) -> None:
    env = ICLKitchenEnv(**SMALL, stage=1)
    env.reset(seed=1)
    with pytest.raises(ValueError, match="is not allowed; allowed: 0 forward, 1 left, 2 right$"):
        env.step(action)  # type: ignore[arg-type]


def test_fixed_action_space_keeps_every_agent_action_and_masks_the_stages_own() -> None:
    masks = []
    for stage in (1, 2, 3, 4):
        env = gymnasium.make(ENV_ID, **SMALL, stage=stage, fixed_action_space=True)
        assert env.action_space == gymnasium.spaces.Discrete(N_AGENT_ACTIONS) == gymnasium.spaces.Discrete(10)
        masks.append(np.flatnonzero(env.unwrapped.action_masks()).tolist())
        check_env(env.unwrapped)
        env.close()
    assert masks == [[0, 1, 2], [0, 1, 2, 3], [0, 1, 2, 3], [0, 1, 2, 3, 4]]
    # default mode: the space is the stage's, and every action in it is unmasked
    assert ICLKitchenEnv(**SMALL, stage=2).action_masks().tolist() == [True] * 4


def test_a_masked_action_is_a_no_op_paid_the_step_penalty_and_said_in_info() -> None:
    fixed = ICLKitchenEnv(**SMALL, stage=1, fixed_action_space=True, max_steps=3)  # "find the bread": no pick, no wash
    staged = ICLKitchenEnv(**SMALL, stage=1)
    staged.reset(seed=0)
    for action in (3, 9):
        observation, info = fixed.reset(seed=0)
        assert not fixed.action_masks()[action]
        after, reward, terminated, truncated, step_info = fixed.step(np.array(action))
        assert step_info["masked_action"] is True and step_info["outcome"]["event"] == "masked"
        assert f"action {action}" in step_info["outcome"]["reason"] and "is masked" in step_info["outcome"]["reason"]
        assert reward == pytest.approx(-0.05) and not terminated and not truncated
        assert step_info["state_key"] == info["state_key"] and np.array_equal(after["image"], observation["image"])
        assert step_info["steps"] == 1 and step_info["events"] == []
        with pytest.raises(ValueError, match=f"action {action} is not allowed"):
            staged.step(action)
    assert fixed.step(3)[3] is False and fixed.step(3)[3] is True, "masked steps count toward max_steps"
    fixed.reset(seed=0)
    assert fixed.step(1)[4]["masked_action"] is False


def test_a_masked_action_of_a_table1_stage_is_a_no_op_in_the_stage_s_own_space_too() -> None:
    env = ICLKitchenEnv(layout="kitchen", image_size=32, instruction="wash the apple")
    assert env.action_space.n == 10 and np.flatnonzero(~env.action_masks()).tolist() == [4, 5, 7, 8]
    _, info = env.reset(seed=0)
    _, reward, terminated, _, step_info = env.step(7)
    assert step_info["masked_action"] and reward == pytest.approx(-0.05) and not terminated
    assert step_info["state_key"] == info["state_key"]


def test_stable_baselines3_dqn_learns_predicts_and_moves_to_the_next_stage() -> None:
    sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed")
    import torch

    torch.set_num_threads(1)
    sb3_size = {"layout": "tiny", "image_size": 64}  # SB3's NatureCNN needs 36 px at least
    stage1 = gymnasium.make(ENV_ID, **sb3_size, stage=1, fixed_action_space=True, max_steps=20, max_episode_steps=20)
    model = sb3.DQN("MultiInputPolicy", stage1, learning_starts=50, buffer_size=500, batch_size=16,
                    train_freq=4, seed=2, device="cpu")
    model.learn(total_timesteps=200)
    obs, _ = stage1.reset(seed=5)
    for _ in range(30):  # the idiomatic loop: model.predict gives a 0-d array
        action, _ = model.predict(obs, deterministic=True)
        assert isinstance(action, np.ndarray) and action.shape == ()
        obs, _, terminated, truncated, _ = stage1.step(action)
        if terminated or truncated:
            obs, _ = stage1.reset()
    stage2 = gymnasium.make(ENV_ID, **sb3_size, stage=2, fixed_action_space=True, max_steps=20, max_episode_steps=20)
    model.set_env(stage2)  # the same space at every stage
    model.learn(total_timesteps=100, reset_num_timesteps=False)
    assert model.num_timesteps == 300
    stage1.close()
    stage2.close()

"""Gymnasium env ICLKitchen-v0: checker, spaces, seeding, episodes, rewards, errors."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from icl_instruction_node.core.parser import PAPER_PLAN
from icl_instruction_node.core.plan import InstructionError
from icl_sim_node.core.env import ENV_ID, ICLKitchenEnv
from icl_sim_node.core.tasks import RewardConfig
from icl_sim_node.core.world import Pose


def make(**kwargs: object) -> ICLKitchenEnv:
    options = {"layout": "tiny", "image_size": 32} | kwargs
    return ICLKitchenEnv(**options)  # type: ignore[arg-type]


def play_oracle(env: ICLKitchenEnv, seed: int) -> tuple[float, int, dict]:
    _, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    for action in env.oracle_actions():
        _, reward, terminated, truncated, info = env.step(action)
        total, steps = total + reward, steps + 1
    assert terminated and not truncated and info["is_success"]
    return total, steps, info


@pytest.mark.parametrize("stage", [1, 2, 3, 4])
def test_gymnasium_env_checker_passes(stage: int) -> None:
    env = gymnasium.make(ENV_ID, layout="tiny", image_size=32, stage=stage, targets=["bread", "vase"])
    check_env(env.unwrapped)
    assert env.action_space.n == [3, 4, 4, 5][stage - 1]
    env.close()


def test_observation_holds_the_frame_and_the_stage_instruction() -> None:
    env = make(stage=2)
    obs, info = env.reset(seed=3)
    assert obs["image"].shape == (32, 32, 3) and obs["image"].dtype == np.uint8
    assert env.render() is None  # gymnasium's default render_mode
    assert np.array_equal(obs["image"], make(stage=2, render_mode="rgb_array").reset(seed=3)[0]["image"])
    assert np.array_equal(obs["instruction"], env.vocabulary.encode("find the bread, take it", 16))
    assert info["plan"]["text"] == "find the bread, take it"
    assert set(info) >= {"state_key", "ground_truth", "subtask_index", "shortest_path_length", "plan", "events"}


def test_same_seed_and_actions_give_identical_observations() -> None:
    def episode() -> list:
        env = make(targets=["bread", "apple", "bowl"])
        obs, info = env.reset(seed=42)
        trace = [(obs["image"], obs["instruction"], info["state_key"])]
        for action in [0, 0, 1, 0, 3, 2, 0, 4, 0, 1] * 2:
            obs, reward, terminated, truncated, info = env.step(action)
            trace.append((obs["image"], obs["instruction"], info["state_key"], reward))
            if terminated or truncated:
                break
        env.close()
        return trace

    first, second = episode(), episode()
    assert len(first) == len(second)
    for a, b in zip(first, second):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2:] == b[2:]


def test_oracle_episode_pays_the_stage_reward_and_matches_the_shortest_path() -> None:
    env = make()
    _, info = env.reset(seed=7)
    shortest = info["shortest_path_length"]
    total, steps, info = play_oracle(env, seed=7)
    assert steps == shortest and total == pytest.approx(20 - 0.05 * steps)
    assert info["subtask_index"] == 4 and "success" in info["events"]


@pytest.mark.parametrize("reward, expected", [
    (RewardConfig(shaping="positive"), lambda n: 50 - 0.05 * n),
    (RewardConfig(scaling="norm"), lambda n: (20 - 0.05 * n) / 20),
    (RewardConfig(scaling="div10", shaping="positive"), lambda n: (50 - 0.05 * n) / 10),
])
def test_reward_configs_change_the_return(reward: RewardConfig, expected) -> None:
    total, steps, _ = play_oracle(make(reward=reward), seed=2)
    assert total == pytest.approx(expected(steps))


def test_targets_retarget_the_plan_each_episode() -> None:
    env = make(stage=2, targets=["bread", "vase", "bowl"])
    texts = {env.reset(seed=seed)[1]["plan"]["text"] for seed in range(20)}
    assert texts == {"find the bread, take it", "find the vase, take it", "find the bowl, take it"}
    _, info = env.reset(seed=0, options={"target": "apple"})
    assert info["plan"]["subtasks"][1]["object"] == "apple"


def test_episode_starts_are_free_solvable_and_not_already_done() -> None:
    env = make(stage=1)
    for seed in range(15):
        _, info = env.reset(seed=seed)
        assert info["shortest_path_length"] >= 1
        assert "bread" not in [v["name"] for v in info["ground_truth"]["visible"]]


def test_truncation_at_max_steps() -> None:
    env = make(max_steps=3)
    env.reset(seed=0)
    results = [env.step(1)[2:4] for _ in range(3)]
    assert results == [(False, False), (False, False), (False, True)]


def test_wrong_pick_terminates_with_only_the_step_penalty() -> None:
    env = make(layout="kitchen", stage=2)
    env.reset(seed=0, options={"start_pose": Pose(8, 12, 3)})
    _, reward, terminated, truncated, info = env.step(3)
    assert terminated and not truncated and not info["is_success"]
    assert reward == pytest.approx(-0.05) and "failed: picked up 'apple'" in info["events"][0]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)


def test_bad_input_is_an_error_naming_the_value_and_the_allowed_ones() -> None:
    env = make(stage=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action 4 is not allowed; allowed: 0 forward, 1 left, 2 right, 3 pick"):
        env.step(4)
    with pytest.raises(ValueError, match="stage 5 is not allowed; allowed: 1..4"):
        make(stage=5)
    with pytest.raises(ValueError, match="target 'fridge' is not pickable; allowed: bowl, bread"):
        make(targets=["fridge"])
    with pytest.raises(ValueError, match="unknown object 'kettle' in layout 'tiny'"):
        make(targets=["kettle"])
    with pytest.raises(InstructionError, match="slice"):
        make(instruction="slice the bread")
    with pytest.raises(ValueError, match="unknown layout 'attic'"):
        make(layout="attic")
    with pytest.raises(ValueError, match=r"start cell \(4, 3\) is not free \(it is table\)"):
        env.reset(options={"start_pose": (4, 3, 0)})


def test_plan_objects_accepted_directly() -> None:
    env = make(instruction=PAPER_PLAN.stage(0))
    assert env.action_space.n == 3 and env.reset(seed=1)[1]["plan"]["text"] == "find the bread"

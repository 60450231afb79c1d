"""The one episode core: start rule, seeded split, and the same episodes through every wrapper."""
from __future__ import annotations

import numpy as np
import pytest

from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction
from icl_policy_node.core.encoders import FrozenEncoder, make_network
from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_sim_node.core.env import ICLKitchenEnv
from icl_sim_node.core.episode import START_SETS, StartSampler, TaskEpisode
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.sim_session import SimSession
from icl_sim_node.core.world import KitchenWorld, WorldConfig, WorldState

REWARD = RewardConfig(shaping="positive")


@pytest.fixture(scope="module")
def kitchen() -> KitchenWorld:
    world = KitchenWorld(WorldConfig(layout="kitchen", image_size=32))
    yield world
    world.close()


def test_the_split_is_disjoint_seeded_and_covers_every_free_pose(kitchen: KitchenWorld) -> None:
    sampler = StartSampler(kitchen)
    train, heldout = set(sampler.poses("train")), set(sampler.poses("heldout"))
    assert not train & heldout and train | heldout == set(kitchen.free_poses()) == set(sampler.poses("all"))
    assert len(heldout) == round(0.2 * len(kitchen.free_poses()))
    assert sampler.poses("heldout") == StartSampler(kitchen).poses("heldout")  # never depends on a run


def test_every_layout_is_split_on_its_own() -> None:
    with KitchenWorld(WorldConfig(layout="galley", image_size=32)) as galley:
        sampler = StartSampler(galley)
        assert set(sampler.poses("train")) | set(sampler.poses("heldout")) == set(galley.free_poses())
        assert sampler.poses("heldout")


def test_start_rule_excludes_poses_whose_first_subtask_is_already_done(kitchen: KitchenWorld) -> None:
    sampler = StartSampler(kitchen)
    find = parse_instruction("find the bread")
    for start_set in ("train", "heldout"):
        starts = sampler.starts(find, start_set)
        assert starts and set(starts) <= set(sampler.poses(start_set))
        assert not any(find.subtasks[0].verify(kitchen, WorldState(pose)) for pose in starts)
        assert all(sampler.oracle(find).distance(WorldState(pose)) for pose in starts)
    # the old split without the rule held starts that already saw the bread
    done_already = [p for p in sampler.poses("heldout") if find.subtasks[0].verify(kitchen, WorldState(p))]
    assert done_already and not set(done_already) & set(sampler.starts(find, "heldout"))


def test_bad_start_set_and_max_steps_are_errors_naming_them(kitchen: KitchenWorld) -> None:
    with pytest.raises(ValueError, match="unknown start set 'test'; supported: train, heldout, all"):
        StartSampler(kitchen).poses("test")
    with pytest.raises(ValueError, match="max_steps 0 is not allowed"):
        TaskEpisode(kitchen, max_steps=0)
    with pytest.raises(ValueError, match="holdout_fraction must be in"):
        StartSampler(kitchen, holdout_fraction=1.5)
    assert START_SETS == ("train", "heldout", "all")


def test_an_oracle_episode_pays_every_stage_and_ends(kitchen: KitchenWorld) -> None:
    episode = TaskEpisode(kitchen, REWARD)
    episode.reset(PAPER_PLAN, np.random.default_rng(3))
    actions = episode.oracle_actions()
    assert actions is not None and len(actions) == episode.shortest
    steps = [episode.step(action) for action in actions]
    assert steps[-1].terminated and steps[-1].event.success and episode.over
    assert sum(s.reward for s in steps) == pytest.approx(50 - 0.05 * len(actions))
    assert [e for s in steps for e in s.events][-1] == "success"
    after = episode.step(0)  # the world still moves; nothing more is verified or paid
    assert after.event is None and after.reward == 0.0


def test_truncation_is_reported_from_max_steps_on(kitchen: KitchenWorld) -> None:
    episode = TaskEpisode(kitchen, REWARD, max_steps=2)
    episode.reset(PAPER_PLAN, np.random.default_rng(0))
    assert [episode.step(1).truncated for _ in range(3)] == [False, True, True]


def test_a_masked_action_is_a_no_op_unless_masking_is_off_as_in_the_sim(kitchen: KitchenWorld) -> None:
    find = PAPER_PLAN.stage(0)  # "find the bread": motions only
    for mask_actions, expected in ((True, "masked"), (False, "picked or failed")):
        episode = TaskEpisode(kitchen, REWARD, mask_actions=mask_actions)
        start = episode.reset(find, np.random.default_rng(0))
        step = episode.step(3)  # pick up
        assert step.masked is mask_actions and episode.steps == 1
        if mask_actions:
            assert step.outcome.event == "masked" and episode.state == start
            assert step.reward == pytest.approx(REWARD.scaled_step_penalty) and not step.terminated
        else:
            assert step.outcome.event in expected.split(" or ")
    episode = TaskEpisode(kitchen, REWARD)
    episode.reset(None, np.random.default_rng(0))
    assert not episode.step(3).masked, "without a task nothing is masked"
    assert SimSession(kitchen).episode.mask_actions is False, "the sim's services carry out every action"


def _env_episode(seed: int, actions: list[int]) -> list[tuple]:
    env = ICLKitchenEnv(layout="kitchen", instruction=PAPER_PLAN, image_size=32, reward=REWARD, start_set="heldout")
    try:
        obs, info = env.reset(seed=seed)
        rows = [(info["state_key"], 0.0, 0, obs["image"].tobytes())]
        for action in actions:
            obs, reward, terminated, truncated, info = env.step(action)
            rows.append((info["state_key"], reward, info["subtask_index"], obs["image"].tobytes()))
            if terminated:
                break
        return rows
    finally:
        env.close()


def _backend_episode(seed: int, actions: list[int]) -> list[tuple]:
    world = KitchenWorld(WorldConfig(layout="kitchen", image_size=32, render_cache_size=0))
    backend = InProcessBackend(world, FrozenEncoder("sim", make_network("sim")), REWARD, 1, StartSampler(world), "heldout")
    try:
        _, info = backend.reset(0, PAPER_PLAN, seed)
        state = backend.episodes[0].state
        rows = [(tuple(info["state_key"]), 0.0, 0, world.render_state(state).tobytes())]
        for action in actions:
            result = backend.step(0, action)
            state = backend.episodes[0].state
            rows.append((world.state_key(state), result.reward, result.info["subtask_index"],
                         world.render_state(state).tobytes()))
            if result.terminated:
                break
        return rows
    finally:
        backend.close()


def _session_episode(seed: int, actions: list[int]) -> list[tuple]:
    world = KitchenWorld(WorldConfig(layout="kitchen", image_size=32))
    session = SimSession(world, REWARD, start_set="heldout")
    try:
        session.set_plan(PAPER_PLAN.to_json())
        document = session.reset(seed=seed)
        rows = [(document.state_key, 0.0, 0, world.render().tobytes())]
        for action in actions:
            _, document = session.act(action)
            rows.append((document.state_key, document.reward, document.task.subtask_index, world.render().tobytes()))
            if document.task.done:
                break
        return rows
    finally:
        world.close()


@pytest.mark.slow
def test_gym_env_backend_and_sim_session_play_identical_episodes(kitchen: KitchenWorld) -> None:
    for seed in (1, 7):
        episode = TaskEpisode(kitchen, REWARD)
        episode.reset(PAPER_PLAN, np.random.default_rng(seed), "heldout")
        actions = [*episode.oracle_actions()[:-3], 2, 0, 1, *([1, 0] * 3)]  # off the path, then wander
        env, backend, session = (_env_episode(seed, actions), _backend_episode(seed, actions),
                                 _session_episode(seed, actions))
        assert len(env) == len(backend) == len(session) > 10
        for row_env, row_backend, row_session in zip(env, backend, session):
            assert row_env[0] == row_backend[0] == row_session[0]  # same states, from the same start
            assert row_env[1] == pytest.approx(row_backend[1]) == pytest.approx(row_session[1])  # same rewards
            assert row_env[2] == row_backend[2] == row_session[2]  # same task progress
            assert row_env[3] == row_backend[3] == row_session[3]  # same frames

"""The loop guard: plain greedy on new views, the best untried action on a view seen before, the
least-tried once all were tried; and what it buys the shipped model in a kitchen it never saw.
The cycle watch: a situation seen before, and that a frozen greedy policy that comes back to one
never succeeds."""
from __future__ import annotations

import numpy as np
import pytest

from icl_instruction_node.core.parser import parse_instruction
from icl_policy_node.core.loop_guard import CycleWatch, LoopGuard, observation_key
from icl_policy_node.core.policy import Policy
from icl_policy_node.training.evaluate import evaluate
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path

SHIPPED_MODEL = shipped_checkpoint_path()


def view(number: int) -> np.ndarray:
    return np.full(4, number, dtype=np.float32)


def test_a_cycle_is_a_situation_seen_before_in_state_progress_and_model_input() -> None:
    watch, here = CycleWatch(), ("kitchen", 1, 2, 0)
    assert watch.earlier_visit(here, 0, view(1), 0) is None
    assert watch.earlier_visit(here, 1, view(1), 1) is None  # more of the task done: another situation
    assert watch.earlier_visit(here, 0, view(2), 2) is None  # another model input (a frame history)
    assert watch.earlier_visit(("kitchen", 1, 3, 0), 0, view(1), 3) is None
    assert watch.earlier_visit(here, 0, view(1), 4) == 0
    assert watch.earlier_visit(here, 0, view(1), 9) == 0  # the first visit's step
    assert all(watch.earlier_visit(None, 0, view(1), step) is None for step in range(3))  # no state key


def test_a_frozen_greedy_policy_that_comes_back_to_a_situation_repeats_its_steps_since_and_never_ends() -> None:
    """What ``checks.cycle_stop`` rests on, on the shipped model in its kitchen (held-out poses):
    after a revisit, every step (situation, action, reward) is the one a period earlier."""
    from icl_sim_node.core.episode import StartSampler, TaskEpisode
    from icl_sim_node.core.world import KitchenWorld, WorldConfig

    policy = Policy.from_checkpoint(SHIPPED_MODEL)
    world = KitchenWorld(WorldConfig(layout="kitchen", image_size=policy.config.task.image_size))
    episode, rng, cycled = TaskEpisode(world, sampler=StartSampler(world)), np.random.default_rng(7), 0
    for _ in range(300):  # until an episode has cycled (the shipped model cycles from one of its first 300 held-out starts)
        if cycled:
            break
        episode.reset(policy.plan, rng, "heldout")
        watch, steps, cycle, ended = CycleWatch(), [], None, False
        watch.earlier_visit(world.state_key(episode.state), 0, world.render_state(episode.state), 0)
        while len(steps) < 120 and not ended:
            action = policy.act(world.render_state(episode.state), policy.plan)[0]
            result = episode.step(action)
            ended = result.terminated
            steps.append((world.state_key(episode.state), episode.subtask_index, action, result.reward))
            earlier = watch.earlier_visit(*steps[-1][:2], world.render_state(episode.state), len(steps))
            if cycle is None and earlier is not None:
                cycle = (earlier, len(steps))
        if cycle is not None:
            cycled += 1
            first, revisit = cycle
            period = revisit - first
            assert not ended
            assert all(steps[k] == steps[k - period] for k in range(revisit, len(steps)))
    assert cycled == 1  # the shipped model does loop from some held-out poses


def test_new_views_get_the_greedy_action_and_a_seen_view_the_best_untried_one() -> None:
    guard, q = LoopGuard(), [0.1, 0.5, 0.3, 0.9]
    assert guard.choose(view(1), q, [0, 1, 2, 3]) == 3  # greedy
    assert guard.choose(view(2), q, [0, 1, 2, 3]) == 3  # another view: greedy again
    assert [guard.choose(view(1), q, [0, 1, 2, 3]) for _ in range(3)] == [1, 2, 0]  # then by value, untried first
    assert guard.choose(view(1), q, [0, 1, 2, 3]) == 3  # all tried once: least tried, best value on a tie
    assert guard.overrides == 3


def test_only_the_allowed_actions_are_chosen_and_reset_forgets() -> None:
    guard, q = LoopGuard(), [5.0, 0.0, 0.0, 9.0]
    assert {guard.choose(view(1), q, [0, 1, 2]) for _ in range(6)} == {0, 1, 2}  # never the masked 3
    guard.reset()
    assert guard.choose(view(1), q, [0, 1, 2]) == 0 and guard.overrides == 0
    with pytest.raises(ValueError, match="no actions"):
        guard.choose(view(1), q, [])


def test_views_are_told_apart_by_their_bytes() -> None:
    assert observation_key(view(1)) == observation_key(view(1).copy())
    assert observation_key(view(1)) != observation_key(view(2))
    assert len(observation_key(np.zeros((128, 128, 3), np.uint8))) == 16


@pytest.mark.slow
def test_the_guard_lets_the_shipped_model_find_objects_in_a_layout_it_never_saw() -> None:
    """Greedy, the paper-kitchen model loops in the galley (a layout it never trained in) on
    "find X"; the loop guard breaks those loops, so it finds objects there far more often (at
    least 0.3 more of the 20 episodes) and in fewer steps. The shipped model's figures are in
    docs/learning.md, "Loop guard"."""
    kwargs = {"episodes": 20, "layout": "galley", "stage": 1, "device": "cpu"}
    greedy = evaluate(SHIPPED_MODEL, **kwargs)
    guarded = evaluate(SHIPPED_MODEL, loop_guard=True, **kwargs)
    assert guarded.loop_guard and not greedy.loop_guard
    assert guarded.success_rate >= greedy.success_rate + 0.3, (greedy.success_rate, guarded.success_rate)
    assert guarded.mean_length < greedy.mean_length


def test_evaluation_stops_a_cycling_episode_with_the_result_playing_it_out_gives() -> None:
    """``icl evaluate``'s episodes end at a cycle with exactly the result of playing on to the
    step limit (same success, SPL, length, end), in fewer steps: the shipped model finding the
    bread in the galley, where it loops, and doing the whole task in its kitchen."""
    from icl_policy_node.training.evaluate import _evaluation_backend, play_episode

    policy = Policy.from_checkpoint(SHIPPED_MODEL, "cpu")
    for layout, stage_index in (("galley", 0), ("kitchen", 3)):
        backend = _evaluation_backend(policy, layout, "heldout")
        plan, results, steps = policy.plan.stage(stage_index).retarget("bread"), {}, {}
        try:
            for cut in (True, False):
                steps[cut] = 0
                counting = _Counting(backend, steps, cut)
                results[cut] = [play_episode(policy, counting, plan, seed, policy.config.task.maxtime, stop_at_cycle=cut)
                                for seed in range(12)]
        finally:
            backend.close()
        assert results[True] == results[False]
        if layout == "galley":
            assert any(not r.success and r.length == policy.config.task.maxtime for r in results[True])
            assert steps[True] < steps[False]


class _Counting:
    """A backend that counts its steps into ``steps[case]``."""

    def __init__(self, backend: object, steps: dict, case: bool) -> None:
        self.backend, self.steps, self.case = backend, steps, case
        self.n_envs, self.feature_dim = backend.n_envs, backend.feature_dim

    def reset(self, *args: object, **options: object) -> object:
        return self.backend.reset(*args, **options)

    def step(self, env: int, action: int) -> object:
        self.steps[self.case] += 1
        return self.backend.step(env, action)

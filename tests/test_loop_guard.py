"""The loop guard: plain greedy on new views, the best untried action on a view seen before, the
least-tried once all were tried; and what it buys the shipped model in a kitchen it never saw."""
from __future__ import annotations

import numpy as np
import pytest

from icl_policy_node.core.loop_guard import LoopGuard, observation_key
from icl_policy_node.training.evaluate import evaluate
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path

SHIPPED_MODEL = shipped_checkpoint_path()


def view(number: int) -> np.ndarray:
    return np.full(4, number, dtype=np.float32)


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
    """Greedy, the paper-kitchen model loops in the galley on "find X" (0.18 over 60 episodes);
    with the guard it found every object in those 60 (measured when the guard was written)."""
    kwargs = {"episodes": 12, "layout": "galley", "stage": 1, "device": "cpu"}
    greedy = evaluate(SHIPPED_MODEL, **kwargs)
    guarded = evaluate(SHIPPED_MODEL, loop_guard=True, **kwargs)
    assert guarded.loop_guard and not greedy.loop_guard
    assert guarded.success_rate >= greedy.success_rate + 0.4, (greedy.success_rate, guarded.success_rate)
    assert guarded.mean_length < greedy.mean_length

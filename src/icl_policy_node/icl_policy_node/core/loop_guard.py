"""The loop guard: greedy action choice that does not repeat itself where it already got nowhere.

A memoryless greedy policy in a deterministic world loops for good once it comes back to an
observation: a pick or place that fails leaves the frame as it was and is chosen again; turning
left then right shows the same two frames for ever. The guard remembers, per episode, which
actions it took on which observation (a hash of the frozen features or of the camera frame).
On an observation seen before it takes the best-valued action not yet tried there; once every
allowed action was tried, the one tried least often (the better-valued on a tie). On a new
observation it is the plain greedy choice, so a policy that never revisits a view acts exactly
as without it.

It is a recovery behaviour of the policy (like a navigation stack's recoveries when the robot
is stuck), not part of the learned MDQN: ``icl evaluate`` reports with and without it, the
policy node turns it on with its ``loop_guard`` parameter, and training never uses it.

:class:`CycleWatch` is the same fact used the other way round, by the trainer's greedy checks and
``icl evaluate``'s unguarded episodes: once a frozen greedy policy's whole situation (the world's
state, the task's progress and the model's input) comes back, the episode repeats the steps since
its first visit until its step limit and fails, so it can be counted as failed there instead of
playing the cycle out.
"""
from __future__ import annotations

import hashlib
from collections import Counter
from typing import Any, Hashable, Mapping, Sequence

import numpy as np


def observation_key(observation: np.ndarray) -> bytes:
    """A short digest of an observation's bytes (features or a camera frame)."""
    return hashlib.blake2b(np.ascontiguousarray(observation).tobytes(), digest_size=16).digest()


def guard_rows(actions: np.ndarray, guards: Sequence["LoopGuard | None"], views: np.ndarray,
               q_values: np.ndarray, action_ids: Sequence[int]) -> None:
    """Replace ``actions[row]`` by the row's guard's choice on its view, for every row that has a
    guard (rows of ``views`` and ``q_values`` line up with ``actions``)."""
    for row, guard in enumerate(guards):
        if guard is not None:
            actions[row] = guard.choose(views[row], q_values[row], action_ids)


class LoopGuard:
    """Per-episode memory of (observation, action) pairs; :meth:`choose` picks by it."""

    def __init__(self) -> None:
        self._tried: dict[bytes, Counter[int]] = {}
        self.overrides = 0  # choices that differed from the plain greedy one

    def reset(self) -> None:
        """Forget everything: a new episode starts."""
        self._tried.clear()
        self.overrides = 0

    def choose(self, observation: np.ndarray, q_values: Sequence[float], action_ids: Sequence[int]) -> int:
        """The action to take on ``observation`` among ``action_ids`` given their ``q_values``
        (indexed by action id); it is recorded as tried there."""
        if not action_ids:
            raise ValueError("no actions to choose from")
        ranked = sorted(action_ids, key=lambda action: -float(q_values[action]))
        tried = self._tried.setdefault(observation_key(observation), Counter())
        action = min(ranked, key=lambda a: (tried[a], ranked.index(a)))
        if action != ranked[0]:
            self.overrides += 1
        tried[action] += 1
        return action


class CycleWatch:
    """Per-episode record of a frozen greedy policy's situations; :meth:`earlier_visit` says when
    one comes back (see the module docstring)."""

    def __init__(self) -> None:
        self._first: dict[tuple[Hashable, int, bytes], int] = {}

    def earlier_visit(self, state_key: Hashable | None, progress: int, model_input: np.ndarray,
                      step: int) -> int | None:
        """Record that after ``step`` actions the episode is in this situation (``state_key`` of the
        world, ``progress`` = subtasks done, the model's ``model_input``); returns after how many
        actions it was in it before, or None. A backend that gives no state key (None) never
        revisits: the world's state is then unknown."""
        if state_key is None:
            return None
        situation = (state_key, progress, observation_key(model_input))
        earlier = self._first.get(situation)
        if earlier is None:
            self._first[situation] = step
        return earlier

    def after_step(self, info: Mapping[str, Any], model_input: np.ndarray, step: int) -> int | None:
        """:meth:`earlier_visit` of the situation a backend step led to, read from its ``info``
        (``state_key``, ``subtask_index``) and the model input it returned."""
        return self.earlier_visit(info.get("state_key"), info.get("subtask_index", 0), model_input, step)

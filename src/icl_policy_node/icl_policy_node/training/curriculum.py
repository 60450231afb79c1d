"""The incremental curriculum: which stages a run trains, with which plans, budgets and exits.

Stage k (0-based) trains the plan's first k+1 subtasks (the paper's Table II), for every training
object (the instruction retargeted to it), with the action count that stage needs (3 -> 4 -> 5).
Without the curriculum (the paper's baseline) there is one stage: the final one, from scratch,
with the whole run's episode budget.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from icl_instruction_node.core.catalogue import PICKABLE
from icl_instruction_node.core.plan import InstructionError, Plan

from icl_policy_node.core.train_config import TrainConfig


@dataclass(frozen=True)
class Stage:
    """One curriculum stage: ``plans[i]`` is the stage's plan for ``objects[i]``."""

    index: int  # 0-based stage of the instruction (the paper's stage index + 1)
    objects: tuple[str, ...]
    plans: tuple[Plan, ...]
    n_actions: int
    episode_budget: int
    min_episodes: int

    @property
    def action_ids(self) -> tuple[int, ...]:
        """The actions the stage uses (the rest of its head is masked); the same for every object."""
        return self.plans[0].action_ids

    @property
    def name(self) -> str:
        """``stage<k>`` with the paper's 1-based numbering."""
        return f"stage{self.index + 1}"


def resolve_objects(spec: str | tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """Training objects from ``"bowl,bread,vase"``, ``"9"`` (the first N pickable) or a sequence.

    An unknown object or a count outside 1..9 is an :class:`InstructionError` naming it.
    """
    if isinstance(spec, str):
        text = spec.strip()
        if text.isdigit():
            count = int(text)
            if not 1 <= count <= len(PICKABLE):
                raise InstructionError(f"object count {count} out of range; choose 1..{len(PICKABLE)}")
            return PICKABLE[:count]
        spec = [part.strip() for part in text.split(",") if part.strip()]
    objects = tuple(spec)
    unknown = [name for name in objects if name not in PICKABLE]
    if unknown:
        raise InstructionError(f"unknown object(s) {', '.join(map(repr, unknown))}; supported: {', '.join(PICKABLE)}")
    if len(set(objects)) != len(objects):
        raise InstructionError(f"objects listed twice in {', '.join(objects)}")
    return objects


def training_objects(plan: Plan, config: TrainConfig) -> tuple[str, ...]:
    """The objects a run samples per episode: ``config.objects``, or the instruction's own object."""
    return resolve_objects(config.objects) if config.objects else (plan.subtasks[0].object,)


def build_stages(plan: Plan, config: TrainConfig) -> list[Stage]:
    """The stages a run trains, in order (all of them with the curriculum, the last one without)."""
    objects = training_objects(plan, config)
    retargeted = [plan.retarget(name) for name in objects]
    indices = range(plan.n_stages) if config.curriculum else [plan.n_stages - 1]
    budget = config.stage_episodes if config.curriculum else config.stage_episodes * plan.n_stages
    minimum = config.min_stage_episodes if config.curriculum else config.min_stage_episodes * plan.n_stages
    # a stage may end early only once epsilon has decayed
    minimum = max(minimum, math.ceil(config.epsilon_decay_fraction * budget))
    stages = []
    for k in indices:
        plans = tuple(p.stage(k) for p in retargeted)
        stages.append(Stage(k, objects, plans, plans[0].n_actions, budget, min(minimum, budget)))
    return stages


def epsilon_at(episode: int, stage: Stage, config: TrainConfig, first: bool) -> float:
    """Linear decay over the first part of the stage, from ``epsilon_start`` (the run's ``first``
    stage) or ``epsilon_restart`` (later stages, which start from trained weights) to ``epsilon_end``."""
    start = config.epsilon_start if first else config.epsilon_restart
    decay_episodes = max(1.0, config.epsilon_decay_fraction * stage.episode_budget)
    fraction = min(1.0, episode / decay_episodes)
    return start + (config.epsilon_end - start) * fraction


def learning_rate_at(best_check: float | None, config: TrainConfig) -> float:
    """``learning_rate``, times ``learning_rate_drop`` once a greedy check of the stage (``best_check``:
    the best so far, None before the first) has reached ``learning_rate_drop_at``. Every stage starts
    at the full rate."""
    dropped = best_check is not None and best_check >= config.learning_rate_drop_at
    return config.learning_rate * (config.learning_rate_drop if dropped else 1.0)


class SuccessWindow:
    """Success over the last ``size`` episodes *in the order they started*, and the stage's exit rule.

    With several environments, short (successful) episodes finish before long (failed) ones that
    started earlier; counting in order of finishing over-weights successes (a policy that succeeds
    in 70 % of its episodes showed 98 % that way). So an outcome enters the window only when every
    episode started before it has finished.
    """

    def __init__(self, size: int, history: list[bool] | None = None) -> None:
        self.outcomes: deque[bool] = deque(history or [], maxlen=size)
        self._pending: dict[int, bool | None] = {}
        self._next_start = 0

    def add(self, start_index: int, success: bool) -> None:
        """Record the outcome of the episode that was the ``start_index``-th (0, 1, ...) to start."""
        self._pending[start_index] = bool(success)
        self._release()

    def abandon(self, start_index: int) -> None:
        """An episode that was stopped before it ended: it counts neither way."""
        self._pending[start_index] = None
        self._release()

    def _release(self) -> None:
        while self._next_start in self._pending:
            outcome = self._pending.pop(self._next_start)
            if outcome is not None:
                self.outcomes.append(outcome)
            self._next_start += 1

    @property
    def rate(self) -> float:
        """Success rate over the window (0 when empty)."""
        return sum(self.outcomes) / len(self.outcomes) if self.outcomes else 0.0


def stage_done(episodes: int, stage: Stage, greedy_success: float | None, threshold: float) -> bool:
    """True once the stage's budget is spent, or (after its minimum) the greedy success reaches ``threshold``."""
    if episodes >= stage.episode_budget:
        return True
    return greedy_success is not None and episodes >= stage.min_episodes and greedy_success >= threshold

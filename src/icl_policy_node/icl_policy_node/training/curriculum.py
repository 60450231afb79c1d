"""The incremental curriculum: which stages a run trains, with which plans, budgets and exits.

A run trains a set of instructions (:func:`training_plans`): the instruction retargeted to each
training object, or (``instructions``) an instruction set, less the held-out (object, receptacle)
pairs. Stage k (0-based) trains the first k+1 subtasks of each of them (the paper's Table II),
with the action count that stage needs (3 -> 4 -> 5). Without the curriculum (the paper's
baseline) there is one stage: the final one, from scratch, with the whole run's episode budget.
Every episode samples a layout of :func:`training_layouts` and one of the stage's plans.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from icl_instruction_node.core.catalogue import PICKABLE, RECEPTACLES
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_instruction_node.core.templates import Pair, load_instructions, pair_name, pair_of, parse_pairs
from icl_sim_node.core.layouts import parse_layouts

from icl_policy_node.core.train_config import ConfigError, TrainConfig


@dataclass(frozen=True)
class Stage:
    """One curriculum stage: ``plans[i]`` is stage ``index`` of the run's i-th training plan."""

    index: int  # 0-based stage of the instruction (the paper's stage index + 1)
    plans: tuple[Plan, ...]
    n_actions: int
    episode_budget: int
    min_episodes: int

    @property
    def objects(self) -> tuple[str, ...]:
        """``objects[i]``: the object ``plans[i]`` is about (its first subtask's)."""
        return tuple(plan.subtasks[0].object for plan in self.plans)

    @property
    def action_ids(self) -> tuple[int, ...]:
        """The actions the stage uses (the rest of its head is masked); the same for every plan."""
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
    """The objects a run samples per episode: ``config.task.objects``, or the instruction's own object."""
    return resolve_objects(config.task.objects) if config.task.objects else (plan.subtasks[0].object,)


def training_layouts(config: TrainConfig) -> tuple[str, ...]:
    """The layouts a run's episodes sample from: ``config.task.layouts``, else just ``config.task.layout``."""
    return parse_layouts(config.task.layouts) if config.task.layouts else (config.task.layout,)


def heldout_pairs(config: TrainConfig) -> tuple[Pair, ...]:
    """The (object, receptacle) pairs ``config.task.heldout_pairs`` keeps out of training (a malformed or
    unknown one is a :class:`ConfigError` naming it)."""
    try:
        return parse_pairs(config.task.heldout_pairs, PICKABLE, RECEPTACLES)
    except ValueError as error:
        raise ConfigError(f"heldout_pairs: {error}") from None


def candidate_plans(plan: Plan, config: TrainConfig) -> tuple[Plan, ...]:
    """The run's instructions before the held-out pairs are taken out: the instruction set
    ``config.task.instructions`` (templates | paper | FILE), else ``plan`` retargeted to every training
    object. A bad or empty set is a :class:`ConfigError` naming it."""
    if not config.task.instructions:
        return tuple(plan.retarget(name) for name in training_objects(plan, config))
    try:
        return load_instructions(config.task.instructions)
    except ValueError as error:
        raise ConfigError(f"instructions: {error}") from None


def training_plans(plan: Plan, config: TrainConfig) -> tuple[Plan, ...]:
    """The plans a run trains (see the module docstring). All of them must have the stages of the
    first one (as many, each with the same actions), and each held-out pair must be the pair of
    one of them; else a :class:`ConfigError` names the plan or pair."""
    candidates = candidate_plans(plan, config)
    _check_same_stages(candidates)
    held_out = heldout_pairs(config)
    if not held_out:
        return candidates
    pairs = [_pair_or_none(candidate) for candidate in candidates]
    for pair in held_out:
        if pair not in pairs:
            made = [pair_name(made) for made in dict.fromkeys(pairs) if made is not None]
            shown = ", ".join(made[:6]) + (f" and {len(made) - 6} more" if len(made) > 6 else "")
            raise ConfigError(f"held-out pair {pair_name(pair)!r} is made by no training instruction; "
                              f"{_instruction_set(config)} makes {shown or 'no pairs (it places nothing)'}")
    kept = tuple(candidate for candidate, pair in zip(candidates, pairs) if pair not in held_out)
    if not kept:
        raise ConfigError(f"heldout_pairs {config.task.heldout_pairs!r} hold out every instruction of "
                          f"{_instruction_set(config)}")
    return kept


def _pair_or_none(plan: Plan) -> Pair | None:
    """The plan's (object, receptacle) pair, None for a plan that places nothing."""
    try:
        return pair_of(plan)
    except ValueError:
        return None


def _instruction_set(config: TrainConfig) -> str:
    """How an error names the run's instructions."""
    return f"the instruction set {config.task.instructions!r}" if config.task.instructions else "the instruction"


def _check_same_stages(plans: tuple[Plan, ...]) -> None:
    """A :class:`ConfigError` naming the first plan whose stages differ from the first plan's."""
    first = plans[0]
    shape = [first.stage(k).action_ids for k in range(first.n_stages)]
    for other in plans[1:]:
        if [other.stage(k).action_ids for k in range(other.n_stages)] != shape:
            raise ConfigError(f"the training instructions must have the same stages, each with the same actions: "
                              f"{other.text!r} has {other.n_stages} stage(s) with actions "
                              f"{[list(other.stage(k).action_ids) for k in range(other.n_stages)]}, {first.text!r} "
                              f"has {first.n_stages} with {[list(ids) for ids in shape]}")


def build_stages(plan: Plan, config: TrainConfig) -> list[Stage]:
    """The stages a run trains, in order (all of them with the curriculum, the last one without)."""
    plans = training_plans(plan, config)
    n_stages = plans[0].n_stages
    indices = range(n_stages) if config.curriculum.enabled else [n_stages - 1]
    budget = config.curriculum.stage_episodes if config.curriculum.enabled else config.curriculum.stage_episodes * n_stages
    minimum = config.curriculum.min_stage_episodes if config.curriculum.enabled else config.curriculum.min_stage_episodes * n_stages
    # a stage may end early only once epsilon has decayed
    minimum = max(minimum, math.ceil(config.exploration.epsilon_decay_fraction * budget))
    stages = []
    for k in indices:
        stage_plans = tuple(p.stage(k) for p in plans)
        stages.append(Stage(k, stage_plans, stage_plans[0].n_actions, budget, min(minimum, budget)))
    return stages


def epsilon_at(episode: int, stage: Stage, config: TrainConfig, first: bool) -> float:
    """Linear decay over the first part of the stage, from ``epsilon_start`` (the run's ``first``
    stage) or ``epsilon_restart`` (later stages, which start from trained weights) to ``epsilon_end``."""
    start = config.exploration.epsilon_start if first else config.exploration.epsilon_restart
    decay_episodes = max(1.0, config.exploration.epsilon_decay_fraction * stage.episode_budget)
    fraction = min(1.0, episode / decay_episodes)
    return start + (config.exploration.epsilon_end - start) * fraction


def passes(greedy_success: float | None, threshold: float) -> bool:
    """Whether a greedy success (None: none checked yet) reaches ``threshold``: the one test of the
    stage's exit, its retries, its confirmation and the learning-rate drop."""
    return greedy_success is not None and greedy_success >= threshold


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

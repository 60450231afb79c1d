"""Task verification and reward: which subtask of a plan the world state completes, and what it pays.

Each subtask checks itself (:meth:`icl_instruction_node.core.subtasks.Subtask.verify`, in the
style of BabyAI's verifiers) on the state after each step. Subtasks complete in order; one step
can complete several. Picking up an object the plan does not pick (:attr:`Plan.picks`), placing
an object anywhere the plan does not place it (:attr:`Plan.places`), or pouring into a container
the plan does not pour into (:attr:`Plan.pours`) fails the episode; opening, switching, filling
and washing never do. An episode of a plan starts in :func:`start_state`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from icl_instruction_node.core.plan import InstructionError, Plan

from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.world import KitchenWorld, Pose, StepOutcome, WorldState


def start_state(plan: Plan | None, pose: Pose) -> WorldState:
    """Where an episode of ``plan`` starts at ``pose``: the layout's look, hand empty, with every
    openable the plan opens shut and every object it washes dirty (no plan: the layout's look)."""
    if plan is None:
        return WorldState(pose)
    return WorldState(pose, closed=tuple(sorted(plan.opens)), dirty=tuple(sorted(plan.washes)))


def check_plan(world: KitchenWorld, plan: Plan) -> None:
    """Raise ValueError if the plan names an object the world's layout lacks."""
    for subtask in plan.subtasks:
        for name in subtask.names:
            world.check_object(name)


def failure(plan: Plan, outcome: StepOutcome) -> str | None:
    """Why ``outcome`` fails the episode under ``plan`` (wrong pick, place or pour target), or None."""
    if outcome.event == "picked" and outcome.object not in plan.picks:
        return f"picked up {outcome.object!r}; the plan picks {', '.join(sorted(plan.picks)) or 'nothing'}"
    if outcome.event == "placed" and (outcome.object, outcome.receptacle) not in plan.places:
        allowed = ", ".join(f"{o} on {r}" for o, r in sorted(plan.places)) or "nothing"
        return f"placed {outcome.object!r} on {outcome.receptacle!r}; the plan places {allowed}"
    if outcome.event == "poured":
        targets = sorted({target for _, target in plan.pours})
        if outcome.receptacle not in targets:
            return f"poured into {outcome.receptacle!r}; the plan pours into {', '.join(targets) or 'nothing'}"
    return None


def advance(world: KitchenWorld, plan: Plan, progress: int, state: WorldState, outcome: StepOutcome) -> tuple[int, list[int], str | None]:
    """Pure verifier step: ``(new progress, completed subtask indices, failure reason or None)``."""
    reason = failure(plan, outcome)
    if reason is not None:
        return progress, [], reason
    completed: list[int] = []
    while progress < plan.n_stages and plan.subtasks[progress].verify(world, state):
        completed.append(progress)
        progress += 1
    return progress, completed, None


@dataclass(frozen=True)
class TaskEvent:
    """What one step meant for the task."""

    reward: float
    completed: tuple[int, ...]
    success: bool
    failed: bool
    reason: str | None
    subtask_index: int

    @property
    def done(self) -> bool:
        """Whether the episode ended (success or failure)."""
        return self.success or self.failed

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"reward": self.reward, "completed": list(self.completed), "success": self.success, "failed": self.failed,
                "reason": self.reason, "subtask_index": self.subtask_index}


class TaskVerifier:
    """Follows one plan through an episode: completions, success, failure and reward per step."""

    def __init__(self, plan: Plan, reward: RewardConfig | None = None) -> None:
        self.plan = plan
        self.reward = reward or RewardConfig()
        if plan.n_stages > len(self.reward.stage_rewards):
            raise InstructionError(
                f"plan has {plan.n_stages} subtasks but the reward config has {len(self.reward.stage_rewards)} stage rewards"
            )
        self.subtask_index = 0
        self.done = False

    def reset(self, world: KitchenWorld) -> None:
        """Start an episode in ``world`` (checks that its layout has every object of the plan)."""
        check_plan(world, self.plan)
        self.subtask_index = 0
        self.done = False

    def update(self, world: KitchenWorld, outcome: StepOutcome) -> TaskEvent:
        """Judge the step that produced ``outcome`` (``world`` is in the state after it)."""
        if self.done:
            raise RuntimeError("the episode is over; call reset() first")
        self.subtask_index, completed, reason = advance(world, self.plan, self.subtask_index, world.state, outcome)
        success = self.subtask_index == self.plan.n_stages
        last = self.plan.n_stages - 1
        reward = self.reward.scaled_step_penalty + sum(self.reward.completion_reward(i, i == last) for i in completed)
        self.done = success or reason is not None
        return TaskEvent(reward, tuple(completed), success, reason is not None, reason, self.subtask_index)

